"""pip install --no-deps --no-build-isolation ./python: the package, with its gRPC stubs generated from
../proto/navchat/v1 by protoc and grpc_python_plugin (Debian's protobuf-compiler and
protobuf-compiler-grpc) as it is built."""
import os
import shutil
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))


class BuildWithStubs(build_py):
    def run(self):
        super().run()
        out = self.build_lib
        proto = os.path.join(HERE, "..", "proto")
        plugin = shutil.which("grpc_python_plugin") or "/usr/bin/grpc_python_plugin"
        protos = [os.path.join(proto, "navchat", "v1", f) for f in ("simulator.proto", "session_token.proto", "agents.proto")]
        for p in protos:
            if not os.path.exists(p):
                raise SystemExit("%s: missing (build from a navchat checkout: the stubs come from proto/)" % p)
        subprocess.run(["protoc", "-I", proto, "--python_out", out, "--grpc_python_out", out,
                        "--plugin=protoc-gen-grpc_python=" + plugin, *protos], check=True)
        subprocess.run(["protoc", "-I", os.path.join(HERE, "proto"), "--python_out", out,
                        os.path.join(HERE, "proto", "navchat", "_health", "health.proto")], check=True)
        for sub in ("v1", "_health"):
            open(os.path.join(out, "navchat", sub, "__init__.py"), "a").close()


setup(packages=["navchat"], cmdclass={"build_py": BuildWithStubs})
