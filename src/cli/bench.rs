//! `cleave bench`: how fast the geometry core is on real models.
//!
//! Each figure is the mean over as many calls as fit in the time budget, after one
//! warm-up call, on one thread unless it says otherwise.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use cleave::decompose::{DecomposeConfig, Fidelity, apply_genome, decompose};
use cleave::mesh::{Mesh, Plane, Split, snap_tolerance, split, split_pieces};
use cleave::printability::{OverhangEvaluator, PoseOptions, best_pose};
use cleave::report::{PICTURE_SIZE, PictureOptions, render_pictures};
use cleave::search::nsga2::random_genome;
use cleave::search::{Objective, ObjectiveConfig, genome_from_genes, rng};
use glam::DVec3;
use rayon::prelude::*;
use serde_json::json;

use super::{load_solid, print_json, round};

/// Arguments of `cleave bench`.
#[derive(Args)]
pub(crate) struct BenchArgs {
    /// Models to measure (closed STL files).
    #[arg(required = true)]
    models: Vec<PathBuf>,
    /// Seconds to spend on each measurement.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    seconds: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Planes through the middle part of the box with directions spread over the sphere,
/// so the split figure is an average over realistic cuts, not one lucky plane.
fn planes(mesh: &Mesh, count: usize) -> Vec<Plane> {
    let Some(b) = mesh.aabb() else {
        return Vec::new();
    };
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..count)
        .filter_map(|i| {
            let t = (i as f64 + 0.5) / count as f64;
            let z = 1.0 - 2.0 * t;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            let n = DVec3::new(r * a.cos(), r * a.sin(), z);
            // Points in the middle half of the box, along a low-discrepancy sequence.
            let f = |k: f64| ((i as f64 * k).fract() - 0.5) * 0.5;
            let p = b.center() + b.size() * DVec3::new(f(0.618_034), f(0.754_878), f(0.569_840));
            Plane::new(p, n)
        })
        .collect()
}

/// Mean seconds per call of `f(i)` over the budget.
fn time(budget: Duration, mut f: impl FnMut(usize)) -> (f64, usize) {
    f(0);
    let start = Instant::now();
    let mut n = 0;
    while n < 5 || start.elapsed() < budget {
        f(n);
        n += 1;
    }
    (start.elapsed().as_secs_f64() / n as f64, n)
}

pub(crate) fn run(args: BenchArgs) -> anyhow::Result<()> {
    let budget = Duration::from_secs_f64(args.seconds.clamp(0.01, 60.0));
    let mut rows = Vec::new();
    for path in &args.models {
        let model = load_solid(path)?;
        let mesh = &model.mesh;
        let snap = snap_tolerance(mesh);
        let cuts = planes(mesh, 64);

        let (split_s, split_n) = time(budget, |i| {
            let _ = std::hint::black_box(split(mesh, &cuts[i % cuts.len()], 0, snap));
        });
        let (pieces_s, _) = time(budget, |i| {
            let _ = std::hint::black_box(split_pieces(mesh, &cuts[i % cuts.len()], 0, snap));
        });

        let pose_opts = PoseOptions::default();
        let (eval_build_s, _) = time(budget, |_| {
            std::hint::black_box(OverhangEvaluator::new(mesh, &pose_opts.overhang));
        });
        let eval = OverhangEvaluator::new(mesh, &pose_opts.overhang);
        let dirs: Vec<DVec3> = cuts.iter().map(|p| p.normal).collect();
        let (overhang_s, _) = time(budget, |i| {
            std::hint::black_box(eval.area(dirs[i % dirs.len()]));
        });

        // A half model: the lower half cut at mid-height, as the search would see it.
        let mid = Plane::new(mesh.aabb().map_or(DVec3::ZERO, |b| b.center()), DVec3::Z)
            .context("degenerate model")?;
        let half = match split(mesh, &mid, 0, snap)? {
            Split::Both { negative, .. } => negative,
            Split::Negative | Split::Positive => mesh.clone(),
        };
        let (pose_s, _) = time(budget, |_| {
            let _ = std::hint::black_box(best_pose(&half, &pose_opts));
        });

        // Fitness evaluations as the search makes them: random genomes of 1..=6 cuts,
        // one thread, then a generation of 50 evaluated with rayon. Without the memo,
        // which would answer every repeat of the 200 genomes from its caches: this
        // measures the geometry.
        let objective = Objective::new(
            mesh.clone(),
            mesh.aabb().context("empty model")?,
            mesh.signed_volume(),
            ObjectiveConfig::default(),
        )
        .with_memo(None);
        let genomes: Vec<_> = (0..200)
            .map(|i| random_genome(&mut rng::stream(7, 0, i), 6))
            .collect();
        let (eval_s, _) = time(budget, |i| {
            std::hint::black_box(objective.evaluate(&genomes[i % genomes.len()]));
        });
        let (generation_s, _) = time(budget, |i| {
            let start = (i * 50) % 150;
            let batch = &genomes[start..start + 50];
            let scores: Vec<_> = batch.par_iter().map(|g| objective.evaluate(g)).collect();
            std::hint::black_box(scores);
        });

        // The assembly pictures of a four-piece decomposition (two cuts through the
        // middle), numbers engraved, at the size the sheet uses.
        let genome = genome_from_genes(&[0.5, 0.5, 0.5, 0.0, 0.0, 0.5, 0.5, 0.5, 0.0, 0.5]);
        let config = DecomposeConfig {
            fidelity: Fidelity::Ratio(1.0),
            ..DecomposeConfig::default()
        };
        let d = apply_genome(mesh, &genome, &config)?;
        let picture_options = PictureOptions {
            size: PICTURE_SIZE,
            overhang: config.objective.pose.overhang,
            bed: config.objective.pose.build_volume,
        };
        let (pictures_s, _) = time(budget, |_| {
            let _ = std::hint::black_box(render_pictures(&d, &picture_options));
        });

        // The whole default job, as `cleave decompose MODEL` runs it (no files).
        let job = DecomposeConfig::default();
        let decomposed = decompose(mesh, &job, &mut |_| {})?;

        rows.push(json!({
            "model": path.display().to_string(),
            "triangles": mesh.face_count(),
            "split_ms": round(split_s * 1e3, 4),
            "splits_per_s": round(1.0 / split_s, 1),
            "split_calls": split_n,
            "split_into_pieces_ms": round(pieces_s * 1e3, 4),
            "overhang_evaluator_build_ms": round(eval_build_s * 1e3, 4),
            "overhang_us": round(overhang_s * 1e6, 3),
            "overhangs_per_s": round(1.0 / overhang_s, 1),
            "half_triangles": half.face_count(),
            "best_stable_pose_half_ms": round(pose_s * 1e3, 4),
            "poses_per_s": round(1.0 / pose_s, 1),
            "evaluation_ms": round(eval_s * 1e3, 4),
            "evaluations_per_s_one_thread": round(1.0 / eval_s, 1),
            "evaluations_per_s_parallel": round(50.0 / generation_s, 1),
            "pictures": d.pieces.len() + 2,
            "pictures_ms": round(pictures_s * 1e3, 2),
            "decompose_default_s": round(decomposed.wall_s, 3),
            "decompose_default_evaluations": decomposed.evaluations,
            "decompose_default_evaluations_per_s": round(decomposed.evaluations as f64 / decomposed.wall_s, 1),
            "decompose_default_overhang_mm2": round(decomposed.overhang_mm2, 2),
            "decompose_default_cuts": decomposed.cuts.len(),
        }));
    }
    if args.json {
        return print_json(&json!({ "bench": rows }));
    }
    for r in &rows {
        println!(
            "{}  ({} triangles)",
            r["model"].as_str().unwrap_or_default(),
            r["triangles"]
        );
        println!(
            "  plane split (both halves capped)  {:>10.3} ms   {:>10.0} /s",
            r["split_ms"].as_f64().unwrap_or_default(),
            r["splits_per_s"].as_f64().unwrap_or_default()
        );
        println!(
            "  split + connected components      {:>10.3} ms",
            r["split_into_pieces_ms"].as_f64().unwrap_or_default()
        );
        println!(
            "  overhang, one direction           {:>10.3} µs   {:>10.0} /s",
            r["overhang_us"].as_f64().unwrap_or_default(),
            r["overhangs_per_s"].as_f64().unwrap_or_default()
        );
        println!(
            "  best stable pose, half ({:>5} tris) {:>8.3} ms   {:>10.0} /s",
            r["half_triangles"],
            r["best_stable_pose_half_ms"].as_f64().unwrap_or_default(),
            r["poses_per_s"].as_f64().unwrap_or_default()
        );
        println!(
            "  fitness evaluation (1–6 cuts)     {:>10.3} ms   {:>10.0} /s, {:.0} /s on all cores",
            r["evaluation_ms"].as_f64().unwrap_or_default(),
            r["evaluations_per_s_one_thread"]
                .as_f64()
                .unwrap_or_default(),
            r["evaluations_per_s_parallel"].as_f64().unwrap_or_default()
        );
        println!(
            "  assembly pictures ({} at {PICTURE_SIZE} px)  {:>10.1} ms (all cores)",
            r["pictures"],
            r["pictures_ms"].as_f64().unwrap_or_default()
        );
        println!(
            "  default decompose ({} cut(s), {:.1} mm²) {:>8.2} s   {} evaluations, {:.0} /s",
            r["decompose_default_cuts"],
            r["decompose_default_overhang_mm2"]
                .as_f64()
                .unwrap_or_default(),
            r["decompose_default_s"].as_f64().unwrap_or_default(),
            r["decompose_default_evaluations"],
            r["decompose_default_evaluations_per_s"]
                .as_f64()
                .unwrap_or_default()
        );
    }
    Ok(())
}
