#!/usr/bin/env python3
"""Quality table: per model and method, the best overhang (full mesh) with at most
1, 2 and 3 cuts (median and range over seeds), the chosen solution, evaluations and
wall time. Runs the release binary on ../shared/meshes/decimated (or --meshes DIR
--suffix "") with the default settings, labels off; --extra adds flags.

    cargo build --release && python3 scripts/quality.py [--seeds 1,2,3] [--methods hybrid,moga,cmaes]
"""
import argparse, json, os, statistics, subprocess, sys, tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "cleave")
MESHES = os.path.join(ROOT, "..", "shared", "meshes", "decimated")
MODELS = ["bunny", "dolphin", "elephant", "fertility", "homer", "horse"]


def best_within(front, k):
    vals = [p["overhang_mm2"] for p in front if p["cuts"] <= k and p["feasible"]]
    return min(vals) if vals else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--methods", default="hybrid")
    ap.add_argument("--meshes", default=MESHES)
    ap.add_argument("--suffix", default="_10pct")
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--extra", default="", help="extra arguments for cleave decompose")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    print("| model | method | uncut | ≤1 cut | ≤2 cuts | ≤3 cuts | chosen (cuts, mm²) | evaluations | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for model in a.models.split(","):
        path = os.path.join(a.meshes, f"{model}{a.suffix}.stl")
        for method in a.methods.split(","):
            rows = []
            for seed in seeds:
                with tempfile.TemporaryDirectory() as out:
                    cmd = [BIN, "decompose", path, "--method", method, "--no-labels",
                           "--seed", str(seed), "--out", out, "--json"] + a.extra.split()
                    r = subprocess.run(cmd, capture_output=True, text=True)
                    if r.returncode != 0:
                        sys.exit(f"{' '.join(cmd)} failed: {r.stderr}")
                    rows.append(json.loads(r.stdout))
            def cell(k):
                v = [best_within(d["pareto"], k) for d in rows]
                return f"{statistics.median(v):.1f} ({min(v):.1f}–{max(v):.1f})"
            chosen = [(len(d["cuts"]), d["overhang_mm2"]) for d in rows]
            ch = ", ".join(f"{c}/{o:.0f}" for c, o in chosen)
            ev = statistics.median(d["evaluations"] for d in rows)
            walls = [d["wall_s"] for d in rows]
            wall = f"{statistics.median(walls):.1f} ({min(walls):.1f}–{max(walls):.1f})"
            uncut = rows[0]["source"]["overhang_mm2"]["best_pose"]
            print(f"| {model} | {method} | {uncut:.0f} | {cell(1)} | {cell(2)} | {cell(3)} | {ch} | {ev:.0f} | {wall} |", flush=True)


if __name__ == "__main__":
    main()
