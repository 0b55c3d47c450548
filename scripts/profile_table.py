"""Top items of a py-spy profile, by self time and by inclusive time.

    py-spy record -r 250 -f raw -o PROFILE.raw -- python -m kdqn_sumo.cli train ...
    python scripts/profile_table.py PROFILE.raw [--top 25] [--under FUNC]

py-spy's raw format is one collapsed stack a line ("frame;frame;... count", outermost first,
each frame "function (file:line)"). Self time counts the innermost frame; inclusive time every
distinct function on the stack once. ``--under FUNC`` keeps only the stacks through FUNC (e.g.
``step`` of kdqn_sumo/env.py) and gives shares of those. Lines are dropped from the frames so
that a function's samples add up across its lines.
"""

from __future__ import annotations

import argparse
import re
from collections import Counter
from pathlib import Path

_FRAME = re.compile(r"^(?P<func>.*?) \((?P<file>[^:()]+)(?::\d+)?\)$")


def _name(frame: str) -> str:
    m = _FRAME.match(frame.strip())
    if not m:
        return frame.strip()
    path = m["file"]
    for marker in ("kdqn_sumo/", "site-packages/", "lib/python3.11/"):
        if marker in path:
            path = path.split(marker, 1)[1]
            if marker == "kdqn_sumo/":
                path = "kdqn_sumo/" + path
            break
    return f"{m['func']} ({path})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile", type=Path)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--under", default="", help="only stacks through this function name")
    args = ap.parse_args()
    self_t: Counter[str] = Counter()
    incl: Counter[str] = Counter()
    total = 0
    for line in args.profile.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = [_name(f) for f in stack.split(";")]
        if args.under:
            hits = [i for i, f in enumerate(frames) if f.startswith(args.under + " ")]
            if not hits:
                continue
            frames = frames[hits[0] :]
        n = int(count)
        total += n
        self_t[frames[-1]] += n
        for f in set(frames):
            incl[f] += n
    print(f"{total} samples" + (f" under {args.under}" if args.under else ""))
    print("\n| self % | function |\n|---:|---|")
    for f, n in self_t.most_common(args.top):
        print(f"| {100 * n / total:.1f} | `{f}` |")
    print("\n| inclusive % | function |\n|---:|---|")
    for f, n in incl.most_common(args.top):
        print(f"| {100 * n / total:.1f} | `{f}` |")


if __name__ == "__main__":
    main()
