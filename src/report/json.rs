//! `assembly.json`: the machine-readable record of a decomposition.

use std::path::Path;

use serde_json::{Value, json};

use super::piece_file;
use crate::decompose::{DecomposeConfig, Decomposition};

/// Rounds for the record: enough digits for any use, stable text across runs.
fn r(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    let v = (x * k).round() / k;
    // −0.0 and 0.0 print differently; a record should not.
    if v == 0.0 { 0.0 } else { v }
}

fn vec3(v: glam::DVec3, digits: i32) -> [f64; 3] {
    v.to_array().map(|x| r(x, digits))
}

/// The whole record. Keys scripts rely on: `source.{file, triangles, volume_mm3,
/// overhang_mm2.{as_given, best_pose}}`, `method`, `seed`, `evaluations`, `wall_s`,
/// `cuts[].{point, normal}`, `pieces[].{id, file, triangles, volume_mm3, overhang_mm2,
/// to_model, mates[].{piece, cut}}`, `pareto[].{cuts, overhang_mm2, genome}`,
/// `overhang_mm2`, `reduction`.
pub fn assembly_json(
    d: &Decomposition,
    model: &str,
    source_file: &Path,
    config: &DecomposeConfig,
) -> Value {
    let best = d.source.overhang_best_pose_mm2;
    let reduction = if best > 0.0 {
        1.0 - d.overhang_mm2 / best
    } else {
        0.0
    };
    let pieces: Vec<Value> = d
        .pieces
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // Row-major, as people and numpy read matrices.
            let m = p.to_model.transpose().to_cols_array_2d().map(|row| row.map(|x| r(x, 12)));
            json!({
                "id": i + 1,
                "file": piece_file(model, i),
                "triangles": p.placed.face_count(),
                "volume_mm3": r(p.volume_mm3, 4),
                "overhang_mm2": r(p.overhang_mm2, 4),
                "up": vec3(p.up, 9),
                "to_model": m,
                "mates": p.mates.iter().map(|&(piece, cut)| json!({"piece": piece + 1, "cut": cut + 1})).collect::<Vec<_>>(),
            })
        })
        .collect();
    let pareto: Vec<Value> = d
        .front
        .iter()
        .enumerate()
        .map(|(i, s)| {
            json!({
                "cuts": s.fitness.cuts,
                "overhang_mm2": r(s.fitness.overhang_mm2, 4),
                "feasible": s.fitness.is_feasible(),
                "chosen": i == d.chosen_index,
                "genome": s.genome.iter().flat_map(|c| c.iter().map(|&g| r(g, 15))).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "source": {
            "file": source_file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            "triangles": d.source.triangles,
            "volume_mm3": r(d.source.volume_mm3, 4),
            "overhang_mm2": {
                "as_given": r(d.source.overhang_as_given_mm2, 4),
                "best_pose": r(best, 4),
            },
            "search_triangles": d.source.search_triangles,
        },
        "method": config.search.method,
        "seed": config.search.seed,
        "settings": {
            "max_cuts": config.search.max_cuts,
            "cmaes_seeded": config.search.cmaes_seeded,
            "population": config.search.population,
            "generations": config.search.generations,
            "simplify": config.simplify,
            "critical_angle_deg": config.objective.pose.overhang.critical_angle_deg,
            "bed_tolerance_mm": config.objective.pose.overhang.bed_tolerance_mm,
            "min_piece_fraction": config.objective.min_piece_fraction,
            "build_volume_mm": config.objective.pose.build_volume.map(|b| vec3(b, 6)),
            "overhang_tolerance": config.overhang_tolerance,
        },
        "evaluations": d.evaluations,
        "wall_s": r(d.wall_s, 3),
        "cuts": d.cuts.iter().map(|c| json!({"point": vec3(c.point, 9), "normal": vec3(c.normal, 12)})).collect::<Vec<_>>(),
        "pieces": pieces,
        "pareto": pareto,
        "overhang_mm2": r(d.overhang_mm2, 4),
        "feasible": d.feasible,
        "reduction": r(reduction, 6),
    })
}
