"""Whether two run directories hold the same bytes, timings aside.

`python -m causarm_ray.compare A B` exits 0 when every file of one is in the other with the same
bytes, except that in JSON files the values of timing keys (seconds `*_s` but `*rad_s`, `*_ms`,
`threads`) are left out, and in Markdown the numbers (and verdicts) of a line that states a time, the numbers of
a table column whose header does, and each run directory's own path, are masked. `jobs.json` (a scheduler's file) is left out. It prints each
difference and exits 1 otherwise.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

TIMING_KEY = re.compile(r"((?<!rad)_s|_ms|ms_per_step|^threads)$")
TIME_LINE = re.compile(r"\d s\b|\d s\)|\| s \||wall|time|ms\b|seconds")
NUMBER = re.compile(r"\d+(\.\d+)?(e[-+]?\d+)?")
VERDICT = re.compile(r"\| (yes|no|level|beats|misses) \|")
SKIPPED = {"jobs.json"}


def _strip(value: object) -> object:
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if not TIMING_KEY.search(k)}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


TIME_HEADER = re.compile(r"\bms\b|\bs\b|time|wall|seconds", re.IGNORECASE)


def _markdown(text: str, root: Path) -> list[str]:
    """The lines with run paths and timings masked: a line that states a time, and in a table the
    cells of a column whose header does."""
    lines = text.replace(str(root), "RUN").splitlines()
    out, header = [], None
    for i, line in enumerate(lines):
        if line.startswith("|") and i + 1 < len(lines) and set(lines[i + 1].replace("|", "").strip()) <= set("-: "):
            if lines[i + 1].startswith("|"):
                header = [TIME_HEADER.search(c) is not None for c in line.split("|")]
        if not line.startswith("|"):
            header = None
        if TIME_LINE.search(line):
            # A time, and the verdict against the thesis's time.
            line = VERDICT.sub("#", NUMBER.sub("#", line))
        elif header is not None:
            cells = line.split("|")
            line = "|".join(NUMBER.sub("#", c) if k < len(header) and header[k] else c for k, c in enumerate(cells))
        out.append(line)
    return out


def files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.name not in SKIPPED}


def same(a: Path, b: Path, rel: str) -> bool:
    x, y = (a / rel).read_bytes(), (b / rel).read_bytes()
    if x == y:
        return True
    if rel.endswith(".json"):
        try:
            return _strip(json.loads(x)) == _strip(json.loads(y))
        except ValueError:
            return False
    if rel.endswith(".md"):
        return _markdown(x.decode(), a) == _markdown(y.decode(), b)
    return False


def compare(a: Path, b: Path) -> list[str]:
    """Every difference between the run directories `a` and `b`, as lines."""
    fa, fb = files(a), files(b)
    out = [f"only in {a}: {f}" for f in sorted(fa - fb)] + [f"only in {b}: {f}" for f in sorted(fb - fa)]
    out += [f"differs: {f}" for f in sorted(fa & fb) if not same(a, b, f)]
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m causarm_ray.compare RUN_A RUN_B", file=sys.stderr)
        return 2
    a, b = (Path(p).resolve() for p in args)
    diffs = compare(a, b)
    for d in diffs:
        print(d)
    n = len(files(a) | files(b))
    print(f"{n} files: {'the same bytes, timings aside' if not diffs else f'{len(diffs)} differ'}")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
