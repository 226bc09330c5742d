#!/usr/bin/env python3
"""Connector table: per model, the default decomposition's joints, connectors and pin
sizes; what the joint constraint costs in overhang (the default against a search with
--connectors none); and, with --slice, PrusaSlicer's support for the chosen pieces with
their holes against the same cut without connectors (`cleave apply --connectors none`).

    cargo build --release && python3 scripts/connectors.py [--meshes DIR --suffix ""] [--slice]
"""
import argparse, json, os, subprocess, tempfile, time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "cleave")
MESHES = os.path.join(ROOT, "..", "shared", "meshes", "decimated")
MODELS = ["bunny", "dolphin", "elephant", "fertility", "homer", "horse"]


def run(args):
    subprocess.run([BIN] + args, check=True, capture_output=True)


def record(out, name):
    with open(os.path.join(out, name, "assembly.json")) as f:
        return json.load(f)


def support(out, name):
    run(["verify", os.path.join(out, name), "--no-plates"])
    s = record(out, name)["slicing"]["support"]
    return s["support_after_cm3"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--meshes", default=MESHES)
    ap.add_argument("--suffix", default="_10pct")
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--seed", default="1")
    ap.add_argument("--slice", action="store_true")
    a = ap.parse_args()
    print("| model | cuts | joints | ≥ 3 cm² with a pin | connectors | pins | overhang dowel / none-search mm² | wall s dowel / none | support dowel / none cm³ |")
    print("|---|---|---|---|---|---|---|---|---|")
    for model in a.models.split(","):
        name = f"{model}{a.suffix}"
        path = os.path.join(a.meshes, f"{name}.stl")
        with tempfile.TemporaryDirectory() as tmp:
            dowel, none, same = (os.path.join(tmp, d) for d in ("dowel", "none", "same"))
            t0 = time.time()
            run(["decompose", path, "--no-labels", "--seed", a.seed, "--out", dowel])
            t1 = time.time()
            run(["decompose", path, "--no-labels", "--seed", a.seed, "--connectors", "none", "--out", none])
            t2 = time.time()
            r, n = record(dowel, name), record(none, name)
            joints = r.get("joints", [])
            big = [j for j in joints if j["area_mm2"] >= 300]
            held = sum(1 for j in big if j["connectors"] > 0)
            pins = ", ".join(f'{p["count"]}×{p["diameter_mm"]:g}×{p["length_mm"]:g}' for p in r.get("pins", []))
            cuts = len(r["cuts"])
            cell = "–"
            if a.slice and cuts:
                chosen = next(p for p in r["pareto"] if p["chosen"])
                genome = ",".join(repr(g) for g in chosen["genome"])
                run(["apply", path, "--no-labels", "--genome", genome, "--connectors", "none", "--out", same])
                cell = f"{support(dowel, name):.3f} / {support(same, name):.3f}"
            print(f"| {name} | {cuts} | {len(joints)} | {held}/{len(big)} | {len(r.get('connectors', []))} | {pins or '–'} "
                  f"| {r['overhang_mm2']:.1f} / {n['overhang_mm2']:.1f} | {t1 - t0:.1f} / {t2 - t1:.1f} | {cell} |", flush=True)


if __name__ == "__main__":
    main()
