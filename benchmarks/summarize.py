"""Merges metrics.csv files into one Table-I-style markdown table and Fig. 3.

    python benchmarks/summarize.py runs/table1_lane/A/metrics.csv runs/table1_lane/B/metrics.csv \
        --out runs/table1_lane
"""

import argparse
from pathlib import Path

from torchrl_upms.record.fig3 import plot_fig3
from torchrl_upms.record.reports import read_metrics_csv, summarize, summary_markdown
from torchrl_upms.trainers.algorithms import TABLE_ORDER

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("csv", nargs="+")
parser.add_argument("--out", default=None, help="write table.md and fig3.png there")
args = parser.parse_args()

rows = read_metrics_csv(*args.csv)
present = {r["algorithm"] for r in rows}
order = [a for a in TABLE_ORDER if a in present] + sorted(present - set(TABLE_ORDER))
seeds = len({r["seed"] for r in rows})
table = summary_markdown(summarize(rows, order), seeds=seeds)
print(table)
if args.out:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table + "\n")
    plot_fig3(rows, out / "fig3.png")
    print(f"\nwrote {out / 'table.md'} and {out / 'fig3.png'}")
