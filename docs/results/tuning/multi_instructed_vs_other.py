"""Where a multi-task run's error goes on its puck instructions: the instructed puck's final
distance to its goal, and the other puck's to its start (its goal: stay), over the fixed evaluation
set's puck episodes, from each run's evaluation.csv.

    python docs/results/tuning/multi_instructed_vs_other.py RUNS_DIR [BACKEND]

Prints one line per (method, seed) of RUNS_DIR/multi/BACKEND (default mujoco).
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np


def split(evaluation_csv: Path) -> tuple[float, float, int]:
    """(instructed puck cm, other puck cm, episodes) over the puck instructions of one run."""
    instructed, other = [], []
    with open(evaluation_csv) as f:
        for row in csv.DictReader(f):
            entity = row["instruction"].split()[0].lower()
            if entity == "arm":
                continue
            distances = json.loads(row["final_distances"])
            instructed.append(100 * distances[entity])
            other.append(100 * next(d for name, d in distances.items() if name not in (entity, "hand")))
    return float(np.mean(instructed)), float(np.mean(other)), len(instructed)


def main():
    root = Path(sys.argv[1]) / "multi" / (sys.argv[2] if len(sys.argv) > 2 else "mujoco")
    for path in sorted(root.glob("*/seed*/evaluation.csv")):
        a, b, n = split(path)
        print(f"{path.parent.parent.name:14s} {path.parent.name}: instructed puck {a:5.2f} cm, "
              f"other puck {b:4.2f} cm ({n} puck episodes)")


if __name__ == "__main__":
    main()
