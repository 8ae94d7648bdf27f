#!/usr/bin/env python3
"""A person at a terminal, driven through tmux: send-keys types, capture-pane reads the screen.

Usage: human_terminal_test.py --bin BUILD_DIR (guide|navigator|ctrl-c)

guide:     navchat up --human-guide, then navchat human guide --stack: each question is on the screen, the
           person's answers reach the navigator (the record's exchanges), the game ends.
navigator: navchat up, then navchat human navigator --stack: a question, a move, an early question, a stop;
           the record has them; navchat human export writes a CVDN game that navchat-sim loads.
ctrl-c:    Ctrl-C at the navigator's question ends the game as abandoned, recorded.
"""
import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Tmux:
    def __init__(self, name, command, cwd):
        self.name = name
        subprocess.run(["tmux", "kill-session", "-t", name], capture_output=True)
        # bash waits out a child that survives Ctrl-C (dash, tmux's sh, would die of it first).
        subprocess.run(["tmux", "new-session", "-d", "-s", name, "-x", "80", "-y", "24", "-c", cwd,
                        "bash", "-c", command + "; echo EXITED $?; sleep 600"], check=True)

    def screen(self):
        return subprocess.run(["tmux", "capture-pane", "-p", "-S", "-", "-t", self.name],
                              capture_output=True, text=True).stdout

    def last_line(self):
        lines = [l for l in self.screen().splitlines() if l.strip()]
        return lines[-1] if lines else ""

    def send(self, *keys):
        subprocess.run(["tmux", "send-keys", "-t", self.name, *keys], check=True)

    def wait(self, predicate, what, timeout=60):
        end = time.time() + timeout
        while time.time() < end:
            s = self.screen()
            if predicate(s):
                return s
            time.sleep(0.2)
        raise AssertionError(f"timed out waiting for {what}; screen:\n{self.screen()}")

    def kill(self):
        subprocess.run(["tmux", "kill-session", "-t", self.name], capture_output=True)


def up(navchat, logs, extra=()):
    p = subprocess.Popen([navchat, "up", "--log-dir", logs, *extra], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = p.stdout.readline()
    assert line.startswith("{"), f"navchat up printed {line!r}"
    return p, json.loads(line)


def records(path):
    with open(path) as f:
        return [json.loads(l)["record"] for l in f if l.strip()]


def check_width(screen):
    wide = [l for l in screen.splitlines() if len(l) > 80]
    assert not wide, f"lines over 80 columns: {wide}"


def test_guide(navchat, tmp):
    port = free_port()
    stack, _ = up(navchat, f"{tmp}/logs", ["--human-guide", f"127.0.0.1:{port}"])
    t = Tmux("navchat-human-guide", f"{navchat} human guide --stack {tmp}/logs --log {tmp}/games.jsonl", tmp)
    try:
        answers = []
        seen = 0
        while True:
            s = t.wait(lambda s: s.count("Your answer>") > seen or "Game over" in s, "a question or the end", 90)
            if s.count("Your answer>") == seen:
                break
            seen = s.count("Your answer>")
            assert "You are the guide" in s and "Question: \"" in s, s
            assert "Only you see this" in s and ("Next steps of the" in s or "goal room" in s), s
            check_width(s)
            answer = f"answer {len(answers)}: go through the door on your left"
            answers.append(answer)
            t.send(answer, "Enter")
        t.wait(lambda s: "Game over" in s, "the end", 120)
        recs = records(f"{tmp}/games.jsonl")
        assert len(recs) == 1, recs
        r = recs[0]
        got = [x["answer"] for x in r["exchanges"]]
        assert got == answers, (got, answers)
        assert r["agents"]["guide"]["policy"] == "human:terminal", r["agents"]
        assert r["end_reason"] in ("stopped", "max_actions"), r["end_reason"]
        print(f"guide: {len(answers)} answers reached the navigator; ended {r['end_reason']}")
    finally:
        t.kill()
        stack.send_signal(signal.SIGINT)
        stack.wait(30)


def test_navigator(navchat, bin_dir, tmp):
    stack, addresses = up(navchat, f"{tmp}/logs")
    t = Tmux("navchat-human-nav", f"{navchat} human navigator --stack {tmp}/logs --log {tmp}/games.jsonl", tmp)
    try:
        s = t.wait(lambda s: s.rstrip().endswith("Ask the guide>"), "the first question prompt")
        assert "You are the navigator: find the room with the plant" in s, s
        assert "Moves from here:" in s, s
        check_width(s)
        t.send("where is the plant?", "Enter")
        s = t.wait(lambda s: s.rstrip().endswith("Move>"), "the move prompt")
        assert "You: where is the plant?" in s and "Guide: " in s, s
        t.send("1", "Enter")
        t.wait(lambda s: s.count("Move>") >= 2, "a move made")
        t.send("?", "Enter")
        t.wait(lambda s: s.rstrip().endswith("Ask the guide>"), "an early question")
        t.send("and now?", "Enter")
        t.wait(lambda s: s.rstrip().endswith("Move>") and "You: and now?" in s, "the answer")
        t.send("s", "Enter")
        s = t.wait(lambda s: "Game over" in s, "the end")
        assert "stopped" in s, s
        r = records(f"{tmp}/games.jsonl")[0]
        assert [x["question"] for x in r["exchanges"]] == ["where is the plant?", "and now?"], r["exchanges"]
        assert r["exchanges"][1]["nav_idx"] > 0 and r["end_reason"] == "stopped", r
        assert r["agents"]["navigator"]["policy"] == "human:terminal"
        # The export loads into navchat-sim and plays there.
        out = subprocess.run([navchat, "human", "export", "--log", f"{tmp}/games.jsonl", "--out", f"{tmp}/human.json"],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        games = json.load(open(f"{tmp}/human.json"))
        g = games[0]
        assert [d["role"] for d in g["dialog_history"]] == ["navigator", "oracle", "navigator", "oracle"], g
        assert g["dialog_history"][2]["message"] == "and now?" and g["end_panos"] and g["planner_nav_steps"], g
        assert g["nav_steps"][0] == g["start_pano"]["pano"]
        sim = subprocess.Popen([f"{bin_dir}/server/navchat-sim", "--address", "127.0.0.1:0", "--episodes", f"human={tmp}/human.json",
                                "--credential", "navigator:me:a-test-token"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = sim.stdout.readline()
        sim.send_signal(signal.SIGTERM)
        err = sim.communicate(timeout=30)[1]
        assert line.startswith('{"listening"'), f"navchat-sim did not load the export: {line!r} {err}"
        print(f"navigator: 2 questions, a move, a stop; exported {len(games)} CVDN game that navchat-sim loads")
    finally:
        t.kill()
        stack.send_signal(signal.SIGINT)
        stack.wait(30)


def test_ctrl_c(navchat, tmp):
    stack, _ = up(navchat, f"{tmp}/logs")
    t = Tmux("navchat-human-ctrlc", f"{navchat} human navigator --stack {tmp}/logs --log {tmp}/games.jsonl", tmp)
    try:
        t.wait(lambda s: s.rstrip().endswith("Ask the guide>"), "the first question prompt")
        t.send("C-c")
        s = t.wait(lambda s: "EXITED" in s, "the program's end")
        assert "abandoned" in s and "EXITED 0" in s, s
        r = records(f"{tmp}/games.jsonl")[0]
        assert r["end_reason"] == "abandoned" and "Ctrl-C" in r["abandoned"], r
        print("ctrl-c: the game is recorded as abandoned")
    finally:
        t.kill()
        stack.send_signal(signal.SIGINT)
        stack.wait(30)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("case", choices=["guide", "navigator", "ctrl-c"])
    a = ap.parse_args()
    if shutil.which("tmux") is None:
        print("tmux is not installed (deploy/install-deps.sh installs it)")
        return 1
    navchat = os.path.abspath(f"{a.bin}/clients/navchat")
    tmp = tempfile.mkdtemp(prefix="navchat-human-")
    try:
        if a.case == "guide":
            test_guide(navchat, tmp)
        elif a.case == "navigator":
            test_navigator(navchat, os.path.abspath(a.bin), tmp)
        else:
            test_ctrl_c(navchat, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
