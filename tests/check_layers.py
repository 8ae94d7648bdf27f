#!/usr/bin/env python3
"""The folders' layers (docs/architecture.md): which folder's files may include which project headers.

Usage: check_layers.py SOURCE_DIR [BUILD_DIR]. With BUILD_DIR, also checks that the agent servers link
no OpenCV themselves (their NEEDED entries; cpp-httplib reaches them only through rpc's /metrics). Prints each violation as FILE:LINE and exits 1 if there is any.
"""
import os
import re
import subprocess
import sys

# folder -> project folders its files must not include (and headers of libraries they must not use).
FORBIDDEN = {
    "simulator": ["rpc/", "sim_client/", "server/", "engine/", "agents/", "clients/", "navchat/v1/", "grpcpp/", "torch/"],
    "rpc": ["simulator/", "sim_client/", "server/", "engine/", "agents/", "clients/", "navchat/v1/", "torch/"],
    "sim_client": ["simulator/", "server/", "engine/", "agents/", "clients/", "torch/"],
    "server": ["agents/", "clients/", "torch/"],
    "engine": ["agents/", "clients/", "torch/", "opencv2/", "httplib"],
    "agents": ["clients/", "server/", "httplib", "opencv2/"],
    "clients": ["server/", "agents/", "torch/"],
}
INCLUDE = re.compile(r'^\s*#\s*include\s*[<"]([^>"]+)[>"]')


def violations(root):
    out = []
    for folder, banned in FORBIDDEN.items():
        for dirpath, _, files in os.walk(os.path.join(root, folder)):
            for name in files:
                if not name.endswith((".h", ".cc", ".in")):
                    continue
                path = os.path.join(dirpath, name)
                with open(path, encoding="utf-8", errors="replace") as f:
                    for n, line in enumerate(f, 1):
                        m = INCLUDE.match(line)
                        if m and any(m.group(1).startswith(b) for b in banned):
                            out.append(f"{os.path.relpath(path, root)}:{n}: {folder}/ may not include {m.group(1)}")
    return out


def linked(build, binary):
    path = os.path.join(build, "agents", binary)
    if not os.path.exists(path):
        return [f"{path}: not built"]
    # The binary's own NEEDED entries: Debian's libtorch_cpu itself needs OpenCV, which is not ours to change.
    dynamic = subprocess.run(["readelf", "-d", path], capture_output=True, text=True, check=True).stdout
    needed = [line for line in dynamic.splitlines() if "(NEEDED)" in line]
    return [f"{binary} links {lib}" for lib in ("libopencv",) if any(lib in n for n in needed)]


def main():
    root = sys.argv[1]
    found = violations(root)
    if len(sys.argv) > 2:
        for b in ("navchat-navigator", "navchat-guide"):
            found += linked(sys.argv[2], b)
    for v in found:
        print(v)
    print(f"layers: {len(FORBIDDEN)} folders checked, {len(found)} violations")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
