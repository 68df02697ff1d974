"""Run benchmarks by name: `python -m benchmarks [spencer fitting vehicle ...]` (default: spencer)."""
import importlib
import sys

QUICK = ["spencer"]


def main(argv: list[str]) -> int:
    for name in argv or QUICK:
        module = importlib.import_module(f"benchmarks.{name}")
        print(f"== benchmarks.{name}")
        module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
