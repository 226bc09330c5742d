use assert_cmd::Command;
use cleave::decompose::{DecomposeConfig, Fidelity, decompose};
use cleave::mesh::{Mesh, check_closed, read_stl};
use cleave::search::Method;
use glam::{DMat4, DVec3};
use serde_json::Value;

use crate::util::{sample, shared_meshes, solid};

fn cleave() -> Command {
    Command::cargo_bin("cleave").unwrap()
}

/// Flags of a quick NSGA-II search on the command line.
const QUICK_MOGA: [&str; 6] = [
    "--method",
    "moga",
    "--generations",
    "5",
    "--population",
    "12",
];

/// A quick search: enough to see that a shape needs no cut.
fn quick(method: Method, seed: u64) -> DecomposeConfig {
    let mut c = DecomposeConfig::default();
    c.search.method = method;
    c.search.seed = seed;
    c.search.population = 24;
    c.search.generations = 20;
    c.search.max_cuts = 3;
    c.fidelity = Fidelity::Ratio(1.0);
    // Known answers are the search's: an engraved number adds its own overhang (a
    // recess in a bed face is a bridge), tested with the labels.
    c.label_pieces = false;
    c
}

/// The default search on the shape as given, up to `max_cuts` cuts.
fn full(method: Method, seed: u64, max_cuts: usize) -> DecomposeConfig {
    let mut c = DecomposeConfig::default();
    c.search.method = method;
    c.search.seed = seed;
    c.search.max_cuts = max_cuts;
    c.fidelity = Fidelity::Ratio(1.0);
    c.label_pieces = false;
    c
}

#[test]
fn sphere_torus_and_mushroom_reach_zero_with_one_cut_by_default_and_under_moga() {
    for name in ["sphere", "torus", "mushroom"] {
        let Some(m) = solid(&format!("synthetic/{name}.stl")) else {
            return;
        };
        // The default (hybrid) is what users get; CMA-ES's fixed schedule is a few
        // times slower here and is tested on its own elsewhere.
        for method in [Method::Moga, Method::Hybrid] {
            // Default settings, up to two cuts, which is all these need.
            let d = decompose(&m, &full(method, 2, 2), &mut |_| {}).unwrap();
            let one_cut = d.front.iter().find(|s| s.fitness.cuts == 1);
            let best1 = one_cut.map(|s| s.fitness.overhang_mm2);
            assert!(
                best1.is_some_and(|o| o < 1.0),
                "{name} {method:?}: best with one cut {best1:?}"
            );
            assert_eq!(
                d.cuts.len(),
                1,
                "{name} {method:?}: chose {} cuts",
                d.cuts.len()
            );
            assert!(
                d.overhang_mm2 < 1.0,
                "{name} {method:?}: {}",
                d.overhang_mm2
            );
        }
    }
}

#[test]
fn shapes_that_already_print_clean_are_left_whole() {
    for name in ["t_shape", "open_box", "arch", "ramps", "jack"] {
        let Some(m) = solid(&format!("synthetic/{name}.stl")) else {
            return;
        };
        for method in [Method::Moga, Method::Cmaes] {
            let d = decompose(&m, &quick(method, 3), &mut |_| {}).unwrap();
            assert_eq!(d.cuts.len(), 0, "{name} {method:?} was cut");
            assert_eq!(d.pieces.len(), 1);
            assert_eq!(d.overhang_mm2, 0.0);
        }
    }
}

fn transform(m: &Mesh, t: DMat4) -> Vec<DVec3> {
    m.vertices()
        .iter()
        .map(|&v| t.transform_point3(v))
        .collect()
}

#[test]
fn pieces_reassemble_into_the_model_by_their_transforms() {
    let dir = tempfile::tempdir().unwrap();
    let out = cleave()
        .arg("decompose")
        .args([
            "--method",
            "moga",
            "--generations",
            "8",
            "--population",
            "16",
            "--seed",
            "5",
            // Without holes the pieces' volumes add up to the model's; the holes and
            // their pins are checked against the model in `connectors`.
            "--connectors",
            "none",
            "--out",
        ])
        .arg(dir.path())
        .arg("--json")
        .assert()
        .success();
    let v: Value = serde_json::from_slice(&out.get_output().stdout).unwrap();
    let source = read_stl(&sample()).unwrap().mesh;
    let b0 = source.aabb().unwrap();
    let result = dir.path().join("bunny_10pct");
    let mut volume = 0.0;
    let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    let pieces = v["pieces"].as_array().unwrap();
    assert!(!pieces.is_empty());
    for p in pieces {
        let mesh = read_stl(&result.join(p["file"].as_str().unwrap()))
            .unwrap()
            .mesh;
        check_closed(&mesh).unwrap();
        let pb = mesh.aabb().unwrap();
        assert!(pb.min.z.abs() < 1e-3, "piece not on the bed: {pb:?}");
        let rows: Vec<Vec<f64>> = serde_json::from_value(p["to_model"].clone()).unwrap();
        let t = DMat4::from_cols_array_2d(&[
            [rows[0][0], rows[1][0], rows[2][0], rows[3][0]],
            [rows[0][1], rows[1][1], rows[2][1], rows[3][1]],
            [rows[0][2], rows[1][2], rows[2][2], rows[3][2]],
            [rows[0][3], rows[1][3], rows[2][3], rows[3][3]],
        ]);
        for q in transform(&mesh, t) {
            lo = lo.min(q);
            hi = hi.max(q);
        }
        volume += mesh.signed_volume();
    }
    let v0 = source.signed_volume();
    assert!(((volume - v0) / v0).abs() < 0.005, "{volume} vs {v0}");
    assert!(
        (lo - b0.min).abs().max_element() < 1e-3 && (hi - b0.max).abs().max_element() < 1e-3,
        "{lo} {hi} vs {b0:?}"
    );
    for key in [
        "method",
        "seed",
        "evaluations",
        "wall_s",
        "cuts",
        "pareto",
        "overhang_mm2",
        "reduction",
    ] {
        assert!(!v[key].is_null(), "no {key}");
    }
    assert!(v["source"]["overhang_mm2"]["best_pose"].as_f64().unwrap() > 0.0);
    assert!(result.join("assembly.json").is_file());
}

#[test]
fn the_same_seed_gives_the_same_record() {
    let dir = tempfile::tempdir().unwrap();
    let run = |sub: &str, threads: &str| {
        cleave()
            .env("RAYON_NUM_THREADS", threads)
            .arg("decompose")
            // The default method, with two cuts on a small search mesh to stay quick;
            // the second cut's extension runs, simplifying, re-scoring and polishing
            // on a finer copy included.
            .args([
                "--max-cuts",
                "2",
                "--search-triangles",
                "1000",
                "--seed",
                "11",
            ])
            .arg("--out")
            .arg(dir.path().join(sub))
            .assert()
            .success();
        let text = std::fs::read_to_string(dir.path().join(sub).join("bunny_10pct/assembly.json"))
            .unwrap();
        let mut v: Value = serde_json::from_str(&text).unwrap();
        v["wall_s"] = Value::Null;
        (
            v,
            dir.path()
                .join(sub)
                .join("bunny_10pct/pieces/bunny_10pct-01.stl"),
        )
    };
    let (a, pa) = run("a", "1");
    let (b, pb) = run("b", "2");
    assert_eq!(a, b);
    assert_eq!(std::fs::read(pa).unwrap(), std::fs::read(pb).unwrap());
}

#[test]
fn a_model_larger_than_the_printer_comes_out_in_pieces_that_fit() {
    let source = read_stl(&sample()).unwrap().mesh;
    let (v, f, _) = source.into_parts();
    let scaled = Mesh::new(v.iter().map(|&p| p * 4.0).collect(), f).unwrap();
    // MOGA's default budget (population 50, 50 generations, up to 6 cuts) on the
    // 10 % mesh: a 400 mm bunny needs about five cuts to fit a 250 × 210 × 210
    // printer. What is tested is that an oversized model is cut until every piece
    // fits; the default method's time on such a model is a benchmark's business.
    let mut c = DecomposeConfig::default();
    c.search.method = Method::Moga;
    c.search.seed = 2;
    c.objective.pose.build_volume = Some(DVec3::new(250.0, 210.0, 210.0));
    let d = decompose(&scaled, &c, &mut |_| {}).unwrap();
    assert!(d.feasible, "{:?}", d.chosen.fitness);
    assert!(d.pieces.len() >= 2);
    for p in &d.pieces {
        let s = p.placed.aabb().unwrap().size();
        assert!(
            s.x <= 250.0 + 1e-6 && s.y <= 210.0 + 1e-6 && s.z <= 210.0 + 1e-6,
            "piece of {s} does not fit"
        );
    }
    // The connectors' holes take a little of the volume, never more.
    let total: f64 = d.pieces.iter().map(|p| p.volume_mm3).sum();
    let share = 1.0 - total / scaled.signed_volume();
    assert!((0.0..0.01).contains(&share), "{share}");
    assert!(!d.connectors.connectors.is_empty());
}

#[test]
fn apply_reproduces_a_stored_solution() {
    let dir = tempfile::tempdir().unwrap();
    cleave()
        .arg("decompose")
        .args(QUICK_MOGA)
        .arg("--out")
        .arg(dir.path().join("a"))
        .assert()
        .success();
    let record = dir.path().join("a/bunny_10pct/assembly.json");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&record).unwrap()).unwrap();
    let last = v["pareto"].as_array().unwrap().len() - 1;
    let out = cleave()
        .arg("apply")
        .arg(sample())
        .arg("--from")
        .arg(&record)
        .args(["--solution", &last.to_string(), "--json"])
        .assert()
        .success();
    let o: Value = serde_json::from_slice(&out.get_output().stdout).unwrap();
    assert_eq!(o["cuts"], v["pareto"][last]["cuts"]);
    assert!(o["feasible"].as_bool().unwrap());
}

/// `cleave decompose` of the bundled sample with a quick NSGA-II and `args`, labels
/// off: its record.
fn sample_record(args: &[&str]) -> Value {
    record_of(None, &[&QUICK_MOGA[..], args].concat())
}

/// `cleave decompose [MODEL] ARGS`, labels off: its record.
fn record_of(model: Option<&std::path::Path>, args: &[&str]) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = cleave();
    cmd.arg("decompose");
    if let Some(model) = model {
        cmd.arg(model);
    }
    let out = cmd
        .args(args)
        .args(["--no-labels", "--json", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_front_is_scored_on_the_full_mesh_and_the_chosen_point_is_the_summary() {
    // Searched on a coarse copy, so the two figures differ.
    let v = sample_record(&["--simplify", "0.05"]);
    let source = &v["source"];
    assert!(source["search_triangles"].as_u64() < source["triangles"].as_u64());
    let front = v["pareto"].as_array().unwrap();
    let chosen: Vec<&Value> = front.iter().filter(|p| p["chosen"] == true).collect();
    assert_eq!(chosen.len(), 1);
    let summary = v["overhang_mm2"].as_f64().unwrap();
    let point = chosen[0]["overhang_mm2"].as_f64().unwrap();
    assert!(
        (point - summary).abs() < 1e-3,
        "front {point} vs summary {summary}"
    );
    assert_eq!(
        chosen[0]["cuts"].as_u64(),
        Some(v["cuts"].as_array().unwrap().len() as u64)
    );
    let differs = front.iter().any(|p| {
        let (full, search) = (
            p["overhang_mm2"].as_f64(),
            p["search_overhang_mm2"].as_f64(),
        );
        full.zip(search).is_some_and(|(f, s)| (f - s).abs() > 0.01)
    });
    assert!(differs, "{front:?}");
    // The front is a front on the full mesh's figures: more cuts, less overhang.
    for w in front.windows(2) {
        assert!(w[0]["cuts"].as_u64() < w[1]["cuts"].as_u64());
        assert!(w[0]["overhang_mm2"].as_f64() > w[1]["overhang_mm2"].as_f64());
    }
}

#[test]
fn a_model_smaller_than_the_search_size_is_searched_as_given() {
    let v = sample_record(&[]);
    assert_eq!(v["source"]["search_triangles"], v["source"]["triangles"]);
    assert_eq!(v["settings"]["search_triangles"], 8000);
    let v = sample_record(&["--search-triangles", "2000"]);
    let n = v["source"]["search_triangles"].as_f64().unwrap();
    assert!((1600.0..=2400.0).contains(&n), "{n}");
}

#[test]
fn the_default_scouts_a_large_search_mesh_on_a_copy_and_still_finds_the_answer() {
    let Some(shared) = shared_meshes() else {
        return;
    };
    // 9,216 triangles, searched at 8,000 and scouted at 3,000; one cut leaves it clean.
    let torus = shared.join("synthetic/torus.stl");
    let v = record_of(Some(torus.as_path()), &[]);
    let source = &v["source"];
    assert_eq!(source["search_triangles"], 8000, "{source}");
    let scout = source["scout_triangles"].as_f64().expect("scouted");
    assert!((2400.0..=3600.0).contains(&scout), "{scout}");
    assert_eq!(v["cuts"].as_array().unwrap().len(), 1);
    assert!(
        v["overhang_mm2"].as_f64().unwrap() < 1.0,
        "{}",
        v["overhang_mm2"]
    );
    // The paper's methods search as they are told.
    let v = record_of(Some(torus.as_path()), &QUICK_MOGA);
    assert!(
        v["source"].get("scout_triangles").is_none(),
        "{}",
        v["source"]
    );
}
