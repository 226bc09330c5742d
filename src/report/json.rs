//! `assembly.json`: the machine-readable record of a decomposition.

use std::path::Path;

use serde_json::{Value, json};

use super::{assembly_steps, colour_hex, piece_colour, piece_file, piece_picture};
use crate::decompose::{DecomposeConfig, Decomposition};
use crate::slicer::GcodeStats;
use crate::slicer::Sliced;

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

/// The whole record. Keys scripts rely on: `source.{file, path, triangles, volume_mm3,
/// overhang_mm2.{as_given, best_pose}}`, `method`, `seed`, `evaluations`, `wall_s`,
/// `cuts[].{point, normal}`, `pieces[].{id, file, colour, triangles, volume_mm3,
/// overhang_mm2, size_mm, up, tilt_deg, rests_on, to_model, mates[].{piece, cut}, label,
/// label_note, picture}`, `steps[].{step, piece, joins[].{piece, cut}}`,
/// `pareto[].{cuts, overhang_mm2, feasible, chosen, genome}`, `pictures.{model,
/// exploded}`, `overhang_mm2`, `feasible`, `reduction`. Pieces and cuts count from 1.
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
            let size = p.placed.aabb().map_or(glam::DVec3::ZERO, |b| b.size());
            // Tilt against the model's own up, as it was designed and is pictured.
            let tilt = p.up.angle_between(glam::DVec3::Z).to_degrees();
            let rests_on = match p.rests_on {
                Some(cut) => json!({"cut": cut + 1}),
                None => json!("surface"),
            };
            let label = p.label.as_ref().map(|l| {
                json!({
                    "text": l.text,
                    "cut": l.cut + 1,
                    "height_mm": r(l.height_mm, 2),
                    "depth_mm": r(l.depth_mm, 3),
                    "recess_mm3": r(l.recess_mm3, 4),
                })
            });
            json!({
                "id": i + 1,
                "file": piece_file(model, i),
                "colour": colour_hex(piece_colour(i)),
                "triangles": p.placed.face_count(),
                "volume_mm3": r(p.volume_mm3, 4),
                "overhang_mm2": r(p.overhang_mm2, 4),
                "size_mm": vec3(size, 3),
                "up": vec3(p.up, 9),
                "tilt_deg": r(tilt, 2),
                "rests_on": rests_on,
                "to_model": m,
                "mates": p.mates.iter().map(|&(piece, cut)| json!({"piece": piece + 1, "cut": cut + 1})).collect::<Vec<_>>(),
                "label": label,
                "label_note": p.label_note,
                "picture": piece_picture(i),
            })
        })
        .collect();
    let mates: Vec<Vec<(usize, usize)>> = d.pieces.iter().map(|p| p.mates.clone()).collect();
    let volumes: Vec<f64> = d.pieces.iter().map(|p| p.volume_mm3).collect();
    let steps: Vec<Value> = assembly_steps(&mates, &volumes)
        .into_iter()
        .enumerate()
        .map(|(k, s)| {
            json!({
                "step": k + 1,
                "piece": s.piece + 1,
                "joins": s.joins.iter().map(|&(piece, cut)| json!({"piece": piece + 1, "cut": cut + 1})).collect::<Vec<_>>(),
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
            // Where it was when cut, so `cleave verify` can find it again.
            // (None for a model that was never a file, such as the bundled sample.)
            "path": source_file.is_file().then(|| std::path::absolute(source_file).ok()).flatten().map(|p| p.to_string_lossy().into_owned()),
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
            "label_pieces": config.label_pieces,
        },
        "evaluations": d.evaluations,
        "wall_s": r(d.wall_s, 3),
        "cuts": d.cuts.iter().map(|c| json!({"point": vec3(c.point, 9), "normal": vec3(c.normal, 12)})).collect::<Vec<_>>(),
        "pieces": pieces,
        "steps": steps,
        "pareto": pareto,
        "pictures": {"model": super::MODEL_PICTURE, "exploded": super::EXPLODED_PICTURE},
        "overhang_mm2": r(d.overhang_mm2, 4),
        "feasible": d.feasible,
        "reduction": r(reduction, 6),
    })
}

/// Filament and time of one slice, as the record gives them.
fn slice_figures(s: &GcodeStats) -> Value {
    json!({
        "filament_mm": r(s.filament_mm, 2),
        "filament_cm3": r(s.filament_cm3(), 3),
        "time_s": s.time_s.map(|t| r(t, 0)),
    })
}

fn with(mut base: Value, extra: Value) -> Value {
    if let (Some(b), Value::Object(e)) = (base.as_object_mut(), extra) {
        b.extend(e);
    }
    base
}

/// The `slicing` section of the record after a successful slicing. Keys: `status`
/// ("ok"), `slicer`, `profile`, `wall_s`, `pieces[].{piece, gcode, filament_mm,
/// filament_cm3, time_s, support_cm3}`, `plates[].{plate, gcode, pieces, filament_mm,
/// filament_cm3, time_s}`, `original.{filament_mm, filament_cm3, time_s, support_cm3}`,
/// `support.{support_before_cm3, support_as_given_cm3, support_after_cm3, saving_cm3, saving_pct,
/// filament_before_cm3, filament_after_cm3, time_before_s, time_after_s}`.
pub fn slicing_json(sliced: &Sliced) -> Value {
    let pieces: Vec<Value> = sliced
        .pieces
        .iter()
        .enumerate()
        .map(|(i, p)| {
            with(
                json!({"piece": i + 1, "gcode": p.file}),
                with(
                    slice_figures(&p.stats),
                    json!({"support_cm3": p.with_support.as_ref().map(|s| r(s.support_cm3(), 3))}),
                ),
            )
        })
        .collect();
    let plates: Vec<Value> = sliced
        .plates
        .iter()
        .enumerate()
        .map(|(k, p)| {
            with(
                json!({
                    "plate": k + 1,
                    "gcode": p.file,
                    "pieces": p.pieces.iter().map(|i| i + 1).collect::<Vec<_>>(),
                }),
                slice_figures(&p.stats),
            )
        })
        .collect();
    let original = sliced.original.as_ref().map(|o| {
        with(
            slice_figures(o),
            json!({"support_cm3": r(o.support_cm3(), 3)}),
        )
    });
    let support = sliced.saving().map(|s| {
        json!({
            "support_before_cm3": r(s.support_before_cm3, 3),
            "support_as_given_cm3": s.support_as_given_cm3.map(|v| r(v, 3)),
            "support_after_cm3": r(s.support_after_cm3, 3),
            "saving_cm3": r(s.saving_cm3, 3),
            "saving_pct": r(s.saving_pct, 2),
            "filament_before_cm3": r(s.filament_before_cm3, 3),
            "filament_after_cm3": r(s.filament_after_cm3, 3),
            "time_before_s": r(s.time_before_s, 0),
            "time_after_s": r(s.time_after_s, 0),
        })
    });
    json!({
        "status": "ok",
        "slicer": sliced.slicer,
        "profile": sliced.profile.as_ref().map(|p| p.display().to_string()),
        "wall_s": r(sliced.wall_s, 2),
        "pieces": pieces,
        "plates": plates,
        "original": original,
        "support": support,
    })
}

/// The `slicing` section of the record when slicing failed: `status` ("failed") and
/// `reason`. The pieces are still there to slice by hand.
pub fn slicing_failed_json(reason: &str) -> Value {
    json!({"status": "failed", "reason": reason})
}
