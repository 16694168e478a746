"""The README's per-action table of the bundled model, written from `posegen eval`'s report.

    python tools/readme_tables.py          # rewrite the table in README.md from reports/
    python tools/readme_tables.py --check  # exit 1 if README.md's table differs from the report's

The table sits between the markers below; tests/test_readme.py checks that it matches the
committed report, so a new model's evaluation cannot leave the README's figures behind.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, "README.md")
REPORT = os.path.join(ROOT, "reports", "table1-bandai-both-datasets.json")
BEGIN, END = "<!-- action-table:begin -->", "<!-- action-table:end -->"

# The actions shown (the report has all 18) and the measures, each with its number format.
ACTIONS = ("walk", "run", "walk-turn-right", "walk-back", "dash", "bow", "byebye", "wave-right-hand")
COLUMNS = (("leg swing (m)", "leg_swing", ".3g"), ("steps / 3 s", "steps", ".2g"), ("speed (m/s)", "speed", ".2f"),
           ("travel (deg)", "travel_deg", ".0f"), ("turn / 3 s (deg)", "turn_deg", ".0f"),
           ("trunk lean (deg)", "lean_deg", ".0f"), ("R-wrist waves / 3 s", "right_wrist_waves", ".2f"),
           ("diversity (m)", "pose_diversity", ".3f"), ("nearest (m)", "nearest_real_m", ".3f"))


def action_table(report: dict) -> str:
    """The markdown table: held-out data / generated, per action and measure."""
    rows = report["rows"]
    data = next(r for r in rows.values() if r["folder"] is None and "per_action" in r)["per_action"]["actions"]
    generated = rows["default"]["per_action"]["actions"]
    lines = ["| action | " + " | ".join(title for title, _, _ in COLUMNS) + " |",
             "|---|" + "---|" * len(COLUMNS)]
    for action in ACTIONS:
        cells = [f"{format(data[action][key], fmt)} / {format(generated[action][key], fmt)}" for _, key, fmt in COLUMNS]
        lines.append(f"| {action} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def readme_with_table(readme: str, table: str) -> str:
    """README text with the block between the markers replaced by the table."""
    if BEGIN not in readme or END not in readme:
        raise SystemExit(f"{README}: no {BEGIN} ... {END} block")
    head, rest = readme.split(BEGIN, 1)
    return head + BEGIN + "\n" + table + "\n" + END + rest.split(END, 1)[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 where README.md differs")
    args = parser.parse_args(argv)
    with open(REPORT, encoding="utf-8") as f:
        table = action_table(json.load(f))
    with open(README, encoding="utf-8") as f:
        readme = f.read()
    new = readme_with_table(readme, table)
    if args.check:
        if new != readme:
            print(f"{README}: the per-action table differs from {REPORT}; run python tools/readme_tables.py")
            return 1
        return 0
    tmp = README + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(new)
    os.replace(tmp, README)
    return 0


if __name__ == "__main__":
    sys.exit(main())
