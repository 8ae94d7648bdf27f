"""`python -m navchat eval`: `navchat eval --coordinator` in Python. It plays a split's games through a
coordinator under each dialogue condition and writes the files navchat eval writes, byte for byte for
the same games: games.jsonl (one line a finished game, appended as it finishes; --resume goes on from
it), results_<condition>.json, gps_<condition>.csv, summary.json and gp_per_question.png (the last with
Debian's python3-opencv, the same OpenCV the C++ draws with), and prints the same table."""
import argparse
import json
import os
import sys
import threading
import time

from google.protobuf import json_format

from navchat import _bleu, _nljson
from navchat.coordinator import Coordinator, game_options, history_name, history_of, horizon_name, rule_name
from navchat.errors import Error
from navchat.v1 import agents_pb2 as apb
from navchat.v1 import simulator_pb2 as pb

__all__ = ["evaluate", "game_log_line", "write_condition", "main"]


def _key(h, episode_id):
    return "%s/%s" % (history_name(h), episode_id)


def game_log_line(history, episode_id, record=None, error=None):
    """One line of games.jsonl (no newline), as clients/evaluation.cc's GameLogLine writes it."""
    line = {"history": history_name(history), "episode_id": episode_id, "ok": record is not None}
    if record is not None:
        line["record"] = _nljson.proto_json(record)
    else:
        line["error"] = error
    return _nljson.dumps(line)


def read_games(path, done):
    """The finished games of an earlier run (a cut last line is dropped and cut off the file)."""
    if not os.path.exists(path):
        return
    with open(path, "rb") as f:
        text = f.read()
    whole = text.rfind(b"\n") + 1
    if whole < len(text):
        with open(path, "r+b") as f:
            f.truncate(whole)
    for n, raw in enumerate(text[:whole].decode("utf-8").splitlines(), 1):
        try:
            j = json.loads(raw)
        except ValueError:
            raise ValueError("%s:%d: not a JSON object" % (path, n)) from None
        if not isinstance(j, dict):
            raise ValueError("%s:%d: not a JSON object" % (path, n))
        if not j.get("ok"):
            continue
        record = apb.GameRecord()
        try:
            json_format.ParseDict(j["record"], record)
        except json_format.ParseError as e:
            raise ValueError("%s:%d: record: not a GameRecord (%s)" % (path, n, e)) from None
        done[_key(history_of(j.get("history", "")), record.episode_id)] = record


def gp_after_each_question(r):
    if not r.HasField("score"):
        return []
    per_point = r.score.gp_per_point
    out = []
    for k in range(len(r.exchanges)):
        if k + 1 < len(r.exchanges):
            at = r.exchanges[k + 1].nav_idx
            if at < 0 or at >= len(per_point):
                return []
            out.append(per_point[at])
        else:
            out.append(r.score.goal_progress)
    return out


def _reference(ep, questions):
    return " ".join(t.message for t in ep.history if t.speaker in ("navigator", "guide")
                    and (t.speaker == "navigator") == questions)


def aggregate(h, episodes, record):
    """engine/aggregate.cc's figures of one condition, in the same order of sums."""
    c = {"history": h, "games": 0, "failed": 0, "scored": 0, "goal_progress": 0.0, "oracle_goal_progress": 0.0,
         "success": 0.0, "spl": 0.0, "stop_rate": 0.0, "mean_actions": 0.0, "mean_rollouts": 0.0,
         "branched_rate": 0.0, "bleu_questions": -1.0,
         "bleu_answers": -1.0, "gp_per_question": []}
    hq, rq, ha, ra = [], [], [], []
    gp_sum, gp_count = [], []
    questions, branched = 0, 0
    for ep in episodes:
        c["games"] += 1
        r = record(ep)
        if r is None:
            c["failed"] += 1
            continue
        c["stop_rate"] += 1.0 if r.end_reason == "stopped" else 0.0
        c["mean_actions"] += len(r.actions)
        c["mean_rollouts"] += r.rollouts
        questions += len(r.exchanges)
        branched += len(r.branch_choices)
        if r.HasField("score"):
            s = r.score
            c["scored"] += 1
            c["goal_progress"] += s.goal_progress
            c["oracle_goal_progress"] += s.oracle_goal_progress
            c["success"] += 1.0 if s.success else 0.0
            c["spl"] += s.spl
            curve = gp_after_each_question(r)
            while len(gp_sum) < len(curve):
                gp_sum.append(0.0)
                gp_count.append(0)
            for k, g in enumerate(curve):
                gp_sum[k] += g
                gp_count[k] += 1
        q, a = _reference(ep, True), _reference(ep, False)
        if q:
            hq.append(_bleu.split_sentence(" ".join(e.question for e in r.exchanges)))
            rq.append([_bleu.split_sentence(q)])
        if a:
            ha.append(_bleu.split_sentence(" ".join(e.answer for e in r.exchanges)))
            ra.append([_bleu.split_sentence(a)])
    played = c["games"] - c["failed"]
    if played > 0:
        c["stop_rate"] /= played
        c["mean_actions"] /= played
        c["mean_rollouts"] /= played
    if questions > 0:
        c["branched_rate"] = branched / questions
    if c["scored"] > 0:
        for k in ("goal_progress", "oracle_goal_progress", "success", "spl"):
            c[k] /= c["scored"]
    if hq:
        c["bleu_questions"] = _bleu.corpus_bleu(hq, rq)
    if ha:
        c["bleu_answers"] = _bleu.corpus_bleu(ha, ra)
    c["gp_per_question"] = [s / n for s, n in zip(gp_sum, gp_count)]
    return c


def _write(path, text):
    tmp = "%s.tmp.%d" % (path, os.getpid())
    with open(tmp, "wb") as f:
        f.write(text.encode("utf-8") if isinstance(text, str) else text)
    os.replace(tmp, path)


def write_condition(h, episodes, done, out_dir, summary):
    """results_<condition>.json and gps_<condition>.csv; the condition's figures."""
    c = aggregate(h, episodes, lambda ep: done.get(_key(h, ep.episode_id)))
    results, csv = [], []
    for ep in episodes:
        r = done.get(_key(h, ep.episode_id))
        if r is None:
            continue
        if not summary["navigator"]:
            summary["navigator"], summary["guide"] = r.agents.navigator.policy, r.agents.guide.policy
        results.append({"inst_idx": ep.episode_id,
                        "trajectory": [[o.viewpoint, o.heading, o.elevation] for o in r.trajectory]})
        if r.HasField("score"):
            csv.append(ep.episode_id + "".join(",%.4f" % g for g in gp_after_each_question(r)) + "\n")
    name = history_name(h)
    _write(os.path.join(out_dir, "results_%s.json" % name), _nljson.dumps(results))
    _write(os.path.join(out_dir, "gps_%s.csv" % name),
           "inst_idx,gp_after_question_1,...,gp_after_the_last (the final GP)\n" + "".join(csv))
    return c


def _options_json(o):
    return {"branches": o.branches, "rollouts": o.rollouts, "rule": rule_name(o.rule), "horizon": horizon_name(o.horizon),
            "horizon_actions": o.horizon_actions, "temperature": float(o.temperature), "seed": o.seed,
            "ask_every": o.ask_every, "max_exchanges": o.max_exchanges, "max_actions": o.max_actions, "budget": o.budget,
            "branch_entropy": float(o.branch_entropy)}


def _summary_json(s, failures):
    conditions = []
    for c in s["conditions"]:
        conditions.append({"history": history_name(c["history"]), "games": c["games"], "failed": c["failed"],
                           "scored": c["scored"], "goal_progress": float(c["goal_progress"]),
                           "oracle_goal_progress": float(c["oracle_goal_progress"]), "success_rate": float(c["success"]),
                           "spl": float(c["spl"]), "stop_rate": float(c["stop_rate"]),
                           "mean_actions": float(c["mean_actions"]),
                           "mean_rollouts": float(c["mean_rollouts"]), "branched_rate": float(c["branched_rate"]),
                           "bleu_questions": None if c["bleu_questions"] < 0 else float(c["bleu_questions"]),
                           "bleu_answers": None if c["bleu_answers"] < 0 else float(c["bleu_answers"]),
                           "gp_per_question": [float(x) for x in c["gp_per_question"]]})
    return {"split": s["split"], "branches": s["branches"], "game_options": _options_json(s["game"]),
            "navigator": s["navigator"], "guide": s["guide"], "conditions": conditions, "failed_games": dict(failures),
            "task": "game"}  # navchat eval --task ndh is C++ only (docs/evaluation.md#ndh)


def write_plot(path, summary):
    """gp_per_question.png as clients/plot.cc draws it (OpenCV's Python binding: the same library).
    Returns False, writing nothing, when python3-opencv is not installed."""
    try:
        import cv2
        import numpy as np
    except ImportError:
        return False
    series = [(history_name(c["history"]), c["gp_per_question"]) for c in summary["conditions"]]
    title = "goal progress (m), %s, N=%d" % (summary["split"], summary["branches"])
    img = np.full((440, 760, 3), 255, dtype=np.uint8)
    x0, w, h = 0, 760, 440
    left, right, top, bottom = x0 + 60, x0 + w - 200, 34, h - 50
    xlo, xhi, ylo, yhi = 1e300, -1e300, 0.0, 1e-9
    for _, ys in series:
        for k, y in enumerate(ys):
            xlo, xhi = min(xlo, float(k + 1)), max(xhi, float(k + 1))
            ylo, yhi = min(ylo, y), max(yhi, y)
    if xlo > xhi:
        xlo = xhi = 1.0
    if xhi == xlo:
        xhi = xlo + 1
    yhi += (yhi - ylo) * 0.05

    def px(x):
        return left + int((right - left) * (x - xlo) / (xhi - xlo))

    def py(y):
        return bottom - int((bottom - top) * (y - ylo) / (yhi - ylo))
    black = (0, 0, 0)
    cv2.line(img, (left, py(ylo)), (left, py(yhi)), black)
    cv2.line(img, (left, py(max(ylo, 0.0))), (right, py(max(ylo, 0.0))), black)
    for i in range(5):
        y, x = ylo + (yhi - ylo) * i / 4, xlo + (xhi - xlo) * i / 4
        cv2.putText(img, "%.3g" % y, (x0 + 6, py(y) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, black)
        cv2.putText(img, "%.4g" % x, (px(x) - 8, bottom + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.38, black)
    cv2.putText(img, title, (left, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, black)
    cv2.putText(img, "question", ((left + right) // 2 - 30, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, black)
    colours = [(200, 80, 30), (40, 160, 40), (30, 30, 200), (140, 0, 140), (0, 140, 140), (90, 90, 90), (0, 140, 255),
               (220, 190, 0), (180, 105, 255), (40, 70, 120), (100, 20, 20), (0, 230, 150)]
    for i, (name, ys) in enumerate(series):
        c = colours[i % len(colours)]
        for k, y in enumerate(ys):
            p = (px(float(k + 1)), py(y))
            if k > 0:
                cv2.line(img, (px(float(k)), py(ys[k - 1])), p, c, 2, cv2.LINE_AA)
            if len(ys) <= 60:
                cv2.circle(img, p, 3, c, cv2.FILLED, cv2.LINE_AA)
        cv2.putText(img, name, (right + 12, top + 16 + 20 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError(path + ": PNG encoding failed")
    _write(path, png.tobytes())
    return True


def format_table(s):
    """clients/evaluation.cc's FormatTable."""
    def cell(x, have):
        return "%.2f" % x if have else "-"
    by = {c["history"]: c for c in s["conditions"]}
    last = s["conditions"][-1]
    g = s["game"]
    out = "split %s · N=%d" % (s["split"], s["branches"])
    if s["branches"] > 1 or g.rollouts > 1:
        out += " (%d rollouts a pair, rule %s, horizon %s)" % (
            g.rollouts, rule_name(g.rule), str(g.horizon_actions) if g.horizon == 0 else horizon_name(g.horizon))
    out += " · navigator %s · guide %s\n" % (s["navigator"], s["guide"])
    out += "%-22s %-28s %-9s %-15s %-8s %-6s\n" % ("", "Goal Progress (m)", "oracle", "BLEU", "", "")
    out += "%-22s %-8s %-9s %-10s %-9s %-7s %-7s %-8s %-6s\n" % ("", "t_O", "QA_{i-1}", "QA_{1:i-1}", "GP", "Q", "A",
                                                                   "success", "SPL")

    def gp(h):
        c = by.get(h)
        return cell(c["goal_progress"], c["scored"] > 0) if c else "-"
    out += "%-22s %-8s %-9s %-10s %-9s %-7s %-7s %-8s %-6s\n" % (
        "%s N=%d" % (s["split"], s["branches"]), gp(apb.HISTORY_TARGET), gp(apb.HISTORY_LAST_QA), gp(apb.HISTORY_ALL),
        cell(last["oracle_goal_progress"], last["scored"] > 0), cell(100 * last["bleu_questions"], last["bleu_questions"] >= 0),
        cell(100 * last["bleu_answers"], last["bleu_answers"] >= 0), cell(100 * last["success"], last["scored"] > 0),
        cell(100 * last["spl"], last["scored"] > 0))
    for c in s["conditions"]:
        played = c["games"] > c["failed"]
        out += ("  %-8s games %d, scored %d, failed %d; oracle GP %s, BLEU Q %s A %s, success %s%%, SPL %s%%; "
                "stopped %s%%, %s actions a game\n") % (
            history_name(c["history"]), c["games"], c["scored"], c["failed"],
            cell(c["oracle_goal_progress"], c["scored"] > 0), cell(100 * c["bleu_questions"], c["bleu_questions"] >= 0),
            cell(100 * c["bleu_answers"], c["bleu_answers"] >= 0), cell(100 * c["success"], c["scored"] > 0),
            cell(100 * c["spl"], c["scored"] > 0), cell(100 * c["stop_rate"], played), cell(c["mean_actions"], played))
    out += "(oracle GP, BLEU, success and SPL of the row: condition %s)\n" % history_name(last["history"])
    return out


def add_references(path, episodes):
    """The dialogues of a CVDN/NDH file as the episodes' BLEU references (navchat eval --references)."""
    with open(path) as f:
        data = json.load(f)
    if not isinstance(data, list):
        raise ValueError("--references %s: expected a JSON list" % path)
    dialogues = {}
    for i, e in enumerate(data):
        ident = e.get("inst_idx", e.get("idx"))
        if ident is None or not isinstance(e.get("dialog_history"), list):
            raise ValueError("--references %s: [%d]: needs idx/inst_idx and dialog_history" % (path, i))
        ident = ident if isinstance(ident, str) else json.dumps(ident)
        dialogues.setdefault(ident, []).extend(
            pb.DialogTurn(speaker="navigator" if t.get("role", "") == "navigator" else "guide", message=t.get("message", ""))
            for t in e["dialog_history"])
    matched = 0
    for ep in episodes:
        if ep.episode_id in dialogues:
            del ep.history[:]
            ep.history.extend(dialogues[ep.episode_id])
            matched += 1
    if matched == 0:
        raise ValueError("--references %s: no episode of the split is in it" % path)


def evaluate(coordinator, split, histories=("all",), options=None, out_dir="navchat-eval", resume=False, limit=0,
             parallel=1, shard=(0, 1), references=None, progress=sys.stderr):
    """navchat eval over `coordinator` (a navchat.Coordinator under an evaluator's credential); returns
    the summary dict. The files go to out_dir as navchat eval writes them."""
    t0 = time.time()
    options = options if options is not None else game_options()
    hs = [history_of(h) if isinstance(h, str) else h for h in histories]
    split_episodes = coordinator.list_episodes(split)
    if references:
        add_references(references, split_episodes)
    if limit > 0:
        split_episodes = split_episodes[:limit]
    if not split_episodes:
        raise ValueError("split '%s': no episodes" % split)
    i, n = shard
    if n < 1 or not 0 <= i < n:
        raise ValueError("--shard %d/%d: expected I/N with 0 <= I < N" % (i, n))
    episodes = split_episodes[i::n]
    os.makedirs(out_dir, exist_ok=True)
    games_path = os.path.join(out_dir, "games.jsonl")
    done = {}
    if resume:
        read_games(games_path, done)
    elif os.path.exists(games_path) and os.path.getsize(games_path) > 0:
        raise ValueError("%s holds an earlier run: --resume continues it, or give another --out" % games_path)
    summary = {"split": split, "game": options, "branches": options.branches, "navigator": "", "guide": "",
               "conditions": [], "played": 0}
    if n > 1:
        game = apb.GameOptions()
        game.CopyFrom(options)
        shard_json = {"shard": i, "of": n, "split": split, "game": _nljson.proto_json(game),
                      "episodes": [_nljson.proto_json(ep) for ep in split_episodes]}
        path = os.path.join(out_dir, "shard.json")
        if not (resume and os.path.exists(path)):
            _write(path, _nljson.dumps(shard_json) + "\n")
    failures = {}
    log = open(games_path, "ab")
    lock = threading.Lock()
    try:
        for h in hs:
            todo = [ep for ep in episodes if _key(h, ep.episode_id) not in done]
            run_id = ""
            if split and todo:
                try:
                    run_id = coordinator.create_run(split, options.max_actions).run_id
                except Error as e:
                    if e.code.name not in ("PERMISSION_DENIED", "UNAUTHENTICATED"):
                        raise
            finished = [len(episodes) - len(todo), 0]
            nxt = [0]

            def worker():
                while True:
                    with lock:
                        if nxt[0] >= len(todo):
                            return
                        ep = todo[nxt[0]]
                        nxt[0] += 1
                    o = apb.GameOptions()
                    o.CopyFrom(options)
                    o.run_id, o.history = run_id, h
                    try:
                        record, error = coordinator.play_game(ep.episode_id, o), None
                    except Error as e:
                        record, error = None, "coordinator: " + e.details
                    line = game_log_line(h, ep.episode_id, record, error)
                    with lock:
                        if record is not None:
                            done[_key(h, ep.episode_id)] = record
                        else:
                            failures[_key(h, ep.episode_id)] = error
                            finished[1] += 1
                        log.write(line.encode("utf-8") + b"\n")
                        log.flush()
                        os.fsync(log.fileno())
                        finished[0] += 1
                        summary["played"] += 1
                        if progress is not None and (finished[0] == len(episodes) or finished[0] % max(1, len(episodes) // 10) == 0):
                            progress.write("%s: %d/%d games%s\n" % (history_name(h), finished[0], len(episodes),
                                                                   ", %d failed" % finished[1] if finished[1] else ""))
            threads = [threading.Thread(target=worker) for _ in range(max(1, parallel))]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            summary["conditions"].append(write_condition(h, episodes, done, out_dir, summary))
    finally:
        log.close()
    write_plot(os.path.join(out_dir, "gp_per_question.png"), summary)
    _write(os.path.join(out_dir, "summary.json"), _nljson.dumps(_summary_json(summary, failures), indent=2) + "\n")
    summary["seconds"] = time.time() - t0
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m navchat eval",
                                 description="navchat eval --coordinator in Python: the same files, byte for byte")
    ap.add_argument("--coordinator", required=True, help="a navchat-coordinator, HOST:PORT")
    ap.add_argument("--token", help="your credential: an evaluator's gets scores")
    ap.add_argument("--token-file", help="the same, from a file (or navchat up's tokens.json)")
    ap.add_argument("--split", default="val_unseen")
    ap.add_argument("--history", default="all", help="target | last-qa | all (several, comma-separated)")
    ap.add_argument("--out", default="navchat-eval")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--parallel", type=int, default=1)
    ap.add_argument("--shard", default="", help="I/N")
    ap.add_argument("--references", help="a CVDN/NDH file with the split's dialogues, for BLEU")
    ap.add_argument("--branches", type=int, default=1)
    ap.add_argument("--rollouts", type=int, default=0)
    ap.add_argument("--rule", default="confidence")
    ap.add_argument("--horizon", default="fixed")
    ap.add_argument("--horizon-actions", type=int, default=5)
    ap.add_argument("--temperature", type=float, default=0.6)
    ap.add_argument("--budget", type=int, default=0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--game-deadline-seconds", type=float, default=1800)
    ap.add_argument("--tls-ca"), ap.add_argument("--tls-client-cert"), ap.add_argument("--tls-client-key")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        shard = (0, 1)
        if a.shard:
            parts = a.shard.split("/")
            if len(parts) != 2 or not all(p.isdigit() for p in parts) or not 0 <= int(parts[0]) < int(parts[1]):
                raise ValueError("--shard '%s': expected I/N with 0 <= I < N (e.g. 0/4)" % a.shard)
            shard = (int(parts[0]), int(parts[1]))
        opts = game_options(branches=a.branches, rollouts=a.rollouts, rule=a.rule, horizon=a.horizon,
                            horizon_actions=a.horizon_actions, temperature=a.temperature, budget=a.budget, seed=a.seed)
        if not (a.token or a.token_file):
            raise ValueError("--token or --token-file: your credential")
        coord = Coordinator(a.coordinator, a.token, a.token_file, role="evaluator", game_timeout=a.game_deadline_seconds,
                            tls_ca=a.tls_ca, tls_cert=a.tls_client_cert, tls_key=a.tls_client_key)
        s = evaluate(coord, a.split, [h for h in a.history.split(",") if h], opts, a.out, a.resume, a.limit, a.parallel,
                     shard, a.references, None if a.quiet else sys.stderr)
    except (ValueError, OSError, Error) as e:
        print("navchat: %s" % e, file=sys.stderr)
        return 1
    sys.stdout.write(format_table(s))
    sec = s["seconds"]
    print("%d games played in %.1f s (%.1f games/min); files in %s" % (s["played"], sec, 60 * s["played"] / sec if sec > 0 else 0.0, a.out))
    return 3 if any(c["failed"] for c in s["conditions"]) else 0
