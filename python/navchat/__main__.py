"""python -m navchat eval ... (docs/python.md)."""
import sys

from navchat import eval as _eval


def main():
    if len(sys.argv) < 2 or sys.argv[1] != "eval":
        print("usage: python -m navchat eval --coordinator ADDR --token-file LOGS/tokens.json [navchat eval's flags]",
              file=sys.stderr)
        return 2
    return _eval.main(sys.argv[2:])


if __name__ == "__main__":
    sys.exit(main())
