#!/usr/bin/python3
"""Writes clients/data_manifest.json: every file of the real data root, its sha256 and size (from a local copy,
../shared/data by default) and the upstream file it comes from, pinned to a commit. Rerun to check:
  /usr/bin/python3 clients/make_data_manifest.py ../shared/data > /tmp/m.json && diff /tmp/m.json clients/data_manifest.json
The upstream commits below were read from the stored GitHub copies (docs/data.md says how)."""
import hashlib
import json
import os
import sys

SIM = "peteanderson80/Matterport3DSimulator"
# connectivity/<scan>_connectivity.json: the commit of the version whose bytes match the local copy.
SIM_COMMIT_OF = {
    "31e93ac18f32664450cd2c15a59a1b56c8a91882": "B6ByNegPMKs EU6Fwq7SyZv QUCTc6BB5sX UwV83HsGsw3 p5wJjkQkbXX",
    "362fb487e9c75f97d824cb0f98e57d2ab30e8baf": "5q7pvUzZiYa X7HyMhZNoso YVUC4YcDtcY ZMojNkEp431 fzynW3qQPVF "
                                                "kEZ7cmS4wCh pRbA3pwrgk9",
    "cd64052a45f1907bd99a6f8af78cc9ff53e48ab1": "17DRP5sb8fy 1LXtFkjw3qL 1pXnuDYAj8r 29hnd4uzFmX 2azQ1b91cZZ "
                                                "2n8kARJN3HM 2t7WUuJeko7 5LpN3gDmAk7 5ZKStnWn8Zo",
    "c456c3b31ca657c3ced1ebf476b5b30061f312a6": "759xd9YjKW5 7y3sRwLe3Va 8194nk5LbLH 82sE5b5pLXE 8WUmhLawc2A "
                                                "ARNzJeq3xxb D7G3Y4RVNrH D7N2EKCX4Sj E9uDoFAP3SH EDJbREhghzL "
                                                "GdvgFV5R1Z5 aayBHfsNo7d ac26ZMwG7aT b8cTxDM8gDG cV4RVeZvu5T "
                                                "dhjEzFoUFzH e9zR4mvMWw7",
}
CVDN, CVDN_COMMIT = "mmurray/cvdn", "52225e91ca9f9eea98f22770b737fdf06384e8c9"
NDH, NDH_COMMIT = "weituo12321/PREVALENT_R2R", "8f5bbba9c039d94b3ebd57eae23bb6092eac416b"
MP, MP_COMMIT = "niessner/Matterport", "4338d01c81380b1ad78cca83206648c9b5233f47"
# The rest of connectivity/ has one version, at this commit.
SIM_DEFAULT = "c1ec4f0d4d411201453e06e6039c66edd7f83501"
# The scene lists behind splits.json, as upstream has them (sha256 of the upstream bytes; docs/data.md).
SCENES = {
    "train": ("tasks/benchmark/scenes_train.txt", 732,
              "05c5abb605bb384a249d3a0aae8435f83f63c2c6b92c4cadff1fc29e9982de86"),
    "val_unseen": ("tasks/benchmark/scenes_val.txt", 132,
                   "7842c723b34741dee494ec9c99c66d568e22e181c1bd4053c5c066425fbe365e"),
    "test": ("tasks/benchmark/scenes_test.txt", 216,
             "f2a6d6fdc871e335eabe598fe0f20e2548f186abac24da868156311b91e6e2d4"),
}


def digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest(), os.path.getsize(path)


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "../../shared/data")
    commit_of = {scan: c for c, scans in SIM_COMMIT_OF.items() for scan in scans.split()}
    files = []

    def add(path, group, repo, commit, upstream_path, **extra):
        sha, size = digest(os.path.join(root, path))
        e = {"path": path, "group": group, "sha256": sha, "size": size}
        if repo:
            e.update({"repo": repo, "commit": commit, "upstream_path": upstream_path})
        e.update(extra)
        files.append(e)

    conn = os.path.join(root, "matterport/connectivity")
    for name in sorted(os.listdir(conn)):
        scan = name.split("_")[0]
        add("matterport/connectivity/" + name, "graphs", SIM, commit_of.get(scan, SIM_DEFAULT), "connectivity/" + name)
    add("matterport/splits.json", "graphs", None, None, None,
        derive="splits",
        sources=[{"split": s, "repo": MP, "commit": MP_COMMIT, "upstream_path": p, "size": n, "sha256": h}
                 for s, (p, n, h) in SCENES.items()])
    for name in ("house_obj_regions.json", "house_region_to_panorama.json", "house_target_tuple.json"):
        add("cvdn/" + name, "cvdn", CVDN, CVDN_COMMIT, "web/mturk/scripts/resources/" + name)
    add("ndh/val_seen.json", "ndh", NDH, NDH_COMMIT, "tasks/NDH/data/val_seen.json",
        original_url="https://cvdn.dev/dataset/NDH/train_val/val_seen.json")
    manifest = {
        "format": 1,
        "about": "navchat data fetch: the real data root's files, pinned upstream (docs/data.md). "
                 "url = base + '/' + repo + '/' + commit + '/' + upstream_path; --mirror replaces base.",
        "base": "https://raw.githubusercontent.com",
        "groups": {"graphs": "Matterport3D Simulator connectivity/ graphs and the house splits",
                   "cvdn": "CVDN house annotations and game set-ups",
                   "ndh": "NDH val_seen (human dialogue)"},
        "files": files,
    }
    json.dump(manifest, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
