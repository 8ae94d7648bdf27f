#!/usr/bin/env python3
"""A guide that only serves is told when its game ends (issue #26).

Usage: human_serve_only_test.py --bin BUILD_DIR

navchat up --human-guide ADDR; `navchat human guide --stack --serve-only` in tmux answers every question;
`navchat eval --coordinator` plays one game through it. The guide's screen must say the game is over
once eval has its record, and not before the first answer.
"""
import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from human_terminal_test import Tmux, free_port, up  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    args = ap.parse_args()
    navchat = os.path.join(os.path.abspath(args.bin), "clients", "navchat")
    tmp = tempfile.mkdtemp(prefix="navchat-serve-only-")
    stack = guide = game = None
    try:
        port = free_port()
        stack, info = up(navchat, f"{tmp}/logs", ["--human-guide", f"127.0.0.1:{port}"])
        guide = Tmux("navchat-serve-only", f"{navchat} human guide --stack {tmp}/logs --serve-only", tmp)
        guide.wait(lambda s: "Waiting for a navigator's question" in s, "the guide serving")
        game = subprocess.Popen([navchat, "eval", "--coordinator", info["coordinator"], "--token-file", info["tokens"],
                                 "--split", "sample", "--history", "all", "--branches", "1", "--limit", "1",
                                 "--out", f"{tmp}/out"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        answers = 0
        end = time.time() + 240
        while game.poll() is None and time.time() < end:
            if guide.last_line().rstrip().endswith("Your answer>"):
                assert "game is over" not in guide.screen(), "told the game is over while it is played"
                guide.send(f"keep going {answers}", "Enter")
                answers += 1
            time.sleep(0.3)
        assert game.poll() == 0, f"navchat eval: {game.poll()} {game.stderr.read()[-500:]}"
        assert answers >= 1, "no question reached the guide"
        screen = guide.wait(lambda s: "the game is over" in s.lower(), "the guide told the game is over", timeout=15)
        joined = subprocess.run(["tmux", "capture-pane", "-p", "-J", "-S", "-", "-t", guide.name],  # wrapped lines joined
                                capture_output=True, text=True).stdout
        wide = [l for l in joined.splitlines() if len(l.rstrip()) > 80 and "Your answer>" not in l]
        assert not wide, f"lines over 80 columns: {wide}"
        print(f"ok - the serve-only guide answered {answers} questions and was told: "
              f"{[l for l in screen.splitlines() if 'game is over' in l.lower()][-1].strip()}")
        print("1 passed, 0 failed")
    except AssertionError as e:
        print(f"FAIL - {e}")
        print("0 passed, 1 failed")
        return 1
    finally:
        if game is not None and game.poll() is None:
            game.kill()
        if guide is not None:
            guide.kill()
        if stack is not None:
            stack.send_signal(signal.SIGINT)
            try:
                stack.wait(timeout=20)
            except subprocess.TimeoutExpired:
                stack.kill()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
