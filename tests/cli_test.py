"""End-to-end tests of the navchat command line on the built-in sample and the real data."""
import argparse
import json
import os
import subprocess
import sys
import tempfile

failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def run(navchat, *args):
    p = subprocess.run([navchat, *args], capture_output=True, text=True)
    lines = [json.loads(l) for l in p.stdout.splitlines() if l.strip()]
    return p.returncode, lines, p.stderr


def world_checks(nc, tmp):
    """navchat world generate | stats | render, and the other commands on a generated directory."""
    gen = tmp + "/world"
    rc, lines, err = run(nc, "world", "generate", "--houses", "6", "--seed", "3", "--out", gen)
    check(rc == 0 and lines[-1]["houses"] == 6 and sum(lines[-1]["games"].values()) > 0, "world generate " + err)
    rc2, lines2, _ = run(nc, "world", "generate", "--houses", "6", "--seed", "3", "--out", tmp + "/world2")
    same = all(open(os.path.join(d, f), "rb").read() == open(os.path.join(d.replace(gen, tmp + "/world2"), f), "rb").read()
               for d, _, files in os.walk(gen) for f in files)
    check(rc2 == 0 and same, "world generate with one seed writes byte-identical files")
    rc, lines, err = run(nc, "world", "stats", gen)
    st = lines[-1] if lines else {}
    check(rc == 0 and st.get("houses") == 6 and st["viewpoints_per_house"]["mean"] > 20 and st["degree"]["mean"] > 2,
          "world stats " + err)
    rc, lines, err = run(nc, "scenes", "--data", gen)
    check(rc == 0 and lines[-1]["total"]["scans"] == 6, "scenes --data on a generated world " + err)
    split = "train" if json.load(open(gen + "/cvdn/train.json")) else "test"
    episodes = gen + "/cvdn/%s.json" % split
    games = json.load(open(episodes))
    rc, lines, err = run(nc, "planner", "--data", gen, "--episodes", episodes)
    check(rc == 0 and len(lines) >= len(games), "planner on a generated world " + err)
    results = [{"inst_idx": g["idx"], "trajectory": [[v, 0, 0] for v in g["nav_steps"]]} for g in games]
    json.dump(results, open(tmp + "/gen_results.json", "w"))
    rc, lines, err = run(nc, "score", "--data", gen, "--episodes", episodes, "--results", tmp + "/gen_results.json")
    check(rc == 0 and lines[-1]["summary"]["success_rate"] == 1.0, "score: the scripted games' paths all succeed " + err)
    g = games[0]
    traj = tmp + "/traj.json"
    json.dump(g["nav_steps"][:5], open(traj, "w"))
    rc, lines, err = run(nc, "world", "render", "--data", gen, "--scan", g["scan"], "--episodes", episodes,
                         "--episode", str(g["idx"]), "--trajectory", traj, "--out", tmp + "/map.png")
    png = open(tmp + "/map.png", "rb").read() if rc == 0 else b""
    check(rc == 0 and png.startswith(b"\x89PNG"), "world render writes a PNG " + err)
    rc, _, err = run(nc, "world", "render", "--data", gen, "--scan", "nope", "--out", tmp + "/x.png")
    check(rc == 1 and "--scan nope" in err and not os.path.exists(tmp + "/x.png"), "world render names an unknown scan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--navchat", required=True)
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    nc = a.navchat
    tmp = tempfile.mkdtemp(prefix="navchat_cli_")

    rc, lines, _ = run(nc, "scenes")
    check(rc == 0 and lines[-1]["total"]["scans"] == 2, "scenes on the built-in sample")
    builtin_total = lines[-1]["total"]
    rc, _, _ = run(nc, "sample", "--out", tmp + "/sample")
    rc, lines, err = run(nc, "scenes", "--connectivity", tmp + "/sample/matterport/connectivity",
                         "--annotations", tmp + "/sample/cvdn")
    check(rc == 0 and lines[-1]["total"] == builtin_total, "the written sample loads like the built-in one " + err)
    world_checks(nc, tmp)
    rc, lines, _ = run(nc, "planner")
    games = json.load(open(tmp + "/sample/cvdn/sample_games.json"))
    check(rc == 0 and [l["planner_path"] for l in lines] == [g["planner_nav_steps"] for g in games],
          "planner on the sample matches its games' planner_nav_steps")

    rc, _, err = run(nc, "walk", "--scan", "sampleFlat01", "--viewpoint", "nope", "--actions", "left")
    check(rc == 1 and "unknown viewpoint 'nope'" in err, "walk names an unknown viewpoint")

    hyp, ref = tmp + "/h.txt", tmp + "/r.txt"
    open(hyp, "w").write("go up the stairs\nturn left\n")
    open(ref, "w").write("go up the stairs\n")
    rc, _, err = run(nc, "bleu", "--hypotheses", hyp, "--references", ref)
    check(rc == 1 and "has 2 lines but" in err, "bleu refuses unpaired files")
    open(ref, "w").write("go up the stairs\nturn right\n")
    rc, lines, _ = run(nc, "bleu", "--hypotheses", hyp, "--references", ref)
    check(rc == 0 and 0 < lines[0]["bleu"] < 1 and lines[0]["sentences"] == 2, "bleu scores paired files")

    data = a.data
    if not os.path.isdir(data + "/matterport/connectivity"):  # ctest's RealDataPresent fails on it
        print("real data missing at '%s': run `navchat data fetch --out DIR`, then NAVCHAT_DATA_DIR=DIR cmake -S . "
              "-B build (docs/data.md); real-data checks not run" % data)
        return
    conn, ndh = data + "/matterport/connectivity", data + "/ndh/val_seen.json"
    episodes = json.load(open(ndh))
    rc, lines, _ = run(nc, "planner", "--connectivity", conn, "--episodes", ndh)
    want = {str(e["inst_idx"]): e["planner_path"] for e in episodes}
    check(rc == 0 and sum(l["planner_path"] == want[l["inst_idx"]] for l in lines) == 382,
          "planner reproduces all 382 NDH planner paths")

    results = [{"inst_idx": e["inst_idx"], "trajectory": [[v, 0, 0] for v in e["player_path"]]} for e in episodes]
    path = tmp + "/human.json"
    json.dump(results, open(path, "w"))
    rc, lines, err = run(nc, "score", "--connectivity", conn, "--episodes", ndh, "--results", path,
                         "--goal", "planner_path")
    summary = lines[-1]["summary"]
    want_sr = sum(e["R2R_success"] for e in episodes) / len(episodes)
    check(rc == 0 and summary["scored"] == 382 and abs(summary["success_rate"] - want_sr) < 1e-12,
          "score: human paths give the file's success rate %.4f" % want_sr)

    bad = results[:3]
    bad[0] = {"inst_idx": bad[0]["inst_idx"], "trajectory": [bad[0]["trajectory"][0], ["deadbeef", 0, 0]]}
    bad[1] = {"inst_idx": bad[1]["inst_idx"], "trajectory": [bad[1]["trajectory"][0], results[5]["trajectory"][-1]]}
    json.dump(bad, open(path, "w"))
    rc, lines, _ = run(nc, "score", "--connectivity", conn, "--episodes", ndh, "--results", path)
    errors = [l for l in lines if "error" in l]
    summary = lines[-1]["summary"]
    check(rc == 3 and summary["scored"] == 1 and summary["invalid"] == 2 and summary["missing"] == 379,
          "score reports invalid and missing items and scores the rest")
    check(any("unknown viewpoint 'deadbeef'" in e["error"] for e in errors), "score names the unknown viewpoint")
    check(any("non-adjacent" in e["error"] or "unknown" in e["error"] for e in errors if e["inst_idx"] == str(bad[1]["inst_idx"])),
          "score names the impossible move")
    open(path, "w").write('[{"inst_idx": 1, "trajectory": [["a", 0')
    rc, _, err = run(nc, "score", "--connectivity", conn, "--episodes", ndh, "--results", path)
    check(rc == 1 and "human.json: invalid JSON" in err, "score names a truncated results file")
    script_checks(nc, tmp, data)


def script_checks(nc, tmp, data):
    """navchat world script on the real CVDN set-ups: splits by house, links not copies, variants, bad input."""
    out = tmp + "/real"
    rc, lines, err = run(nc, "world", "script", "--data", data, "--out", out)
    res = lines[-1] if lines else {}
    g = res.get("games", {})
    check(rc == 0 and res.get("setups") == 1629 and res.get("dropped") == 0 and g.get("val_unseen") == 219 and
          g.get("test") == 291 and g.get("train", 0) + g.get("val_seen", 0) == 1119 and 0 < g.get("val_seen", 0) < 300,
          "world script plays all 1,629 real set-ups: %s %s" % (g, err[-300:]))
    splits = json.load(open(data + "/matterport/splits.json"))
    house = {scan: split for split, scans in splits.items() for scan in scans}
    files = {s: json.load(open("%s/cvdn/%s.json" % (out, s))) for s in ("train", "val_seen", "val_unseen", "test")}
    check(all(house[x["scan"]] == "train" for s in ("train", "val_seen") for x in files[s]) and
          all(house[x["scan"]] == s for s in ("val_unseen", "test") for x in files[s]),
          "train and val_seen games are in train houses only; val_unseen and test games in their own houses")
    tuples = json.load(open(data + "/cvdn/house_target_tuple.json"))
    starts = {(scan, t[1]) for scan, rows in tuples.items() for t in rows}
    check(all((x["scan"], x["start_pano"]["pano"]) in starts for s in files for x in files[s]),
          "every game starts at a real set-up's start viewpoint")
    check(all(x["dialog_history"] and x["dialog_history"][0]["nav_idx"] == 0 for x in files["train"]),
          "every game has a scripted dialogue from its start")
    check(os.path.islink(out + "/matterport/connectivity") and os.path.islink(out + "/cvdn/house_obj_regions.json"),
          "the graphs and annotations are linked, not copied")
    rc, lines, err = run(nc, "scenes", "--data", out)
    check(rc == 0 and lines[-1]["total"]["scans"] == 90, "the written root loads as a data root " + err[-200:])
    # The human NDH val_seen instances, split by game: held out the games with game_idx % 5 == 0.
    human = json.load(open(data + "/ndh/val_seen.json"))
    part = {k: json.load(open("%s/ndh/val_seen_%s.json" % (out, k))) for k in ("train", "heldout")}
    games = {k: {x["game_idx"] for x in v} for k, v in part.items()}
    check(len(part["train"]) + len(part["heldout"]) == len(human) and not games["train"] & games["heldout"] and
          games["heldout"] == {x["game_idx"] for x in human if x["game_idx"] % 5 == 0} and
          res.get("ndh_val_seen", {}).get("heldout", {}).get("games") == len(games["heldout"]) > 0,
          "world script splits the human NDH val_seen instances by game, none in both halves")
    rc, lines, _ = run(nc, "world", "script", "--data", data, "--out", tmp + "/real3", "--games-per-setup", "3")
    g3 = lines[-1]["games"] if lines else {}
    check(rc == 0 and g3.get("val_unseen") == 3 * 219 and g3.get("train") == 3 * g.get("train", -1),
          "--games-per-setup 3 writes three variants of every set-up, in the same splits")
    v = json.load(open(tmp + "/real3/cvdn/val_unseen.json"))
    check(any(v[3 * k]["dialog_history"] != v[3 * k + 1]["dialog_history"] for k in range(20)),
          "the variants' dialogues differ")
    # A data root without its set-ups: named, nothing written.
    broken = tmp + "/broken"
    os.makedirs(broken + "/cvdn")
    os.symlink(os.path.abspath(data + "/matterport"), broken + "/matterport")
    for f in ("house_region_to_panorama.json", "house_obj_regions.json"):
        os.symlink(os.path.abspath(data + "/cvdn/" + f), broken + "/cvdn/" + f)
    rc, _, err = run(nc, "world", "script", "--data", broken, "--out", tmp + "/none")
    check(rc == 1 and "house_target_tuple.json: missing" in err and not os.path.exists(tmp + "/none"),
          "world script names the missing set-up file and writes nothing")
    rc, lines, _ = run(nc, "world", "dialogue-stats", out + "/cvdn/train.json", data + "/ndh/val_seen.json")
    check(rc == 0 and len(lines) == 2 and lines[1]["games"] == 382 and lines[0]["turns_per_game"] > 0,
          "world dialogue-stats reads CVDN and NDH files")


if __name__ == "__main__":
    main()
    print("%d passed, %d failed" % (0, len(failures)) if failures else "cli_test: all checks passed")
    sys.exit(1 if failures else 0)
