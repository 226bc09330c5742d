//! Building a record whole from what a job produced: a decomposition, then its slicing.

use std::path::Path;

use glam::DVec3;

use super::{
    ConnectorRecord, CutRecord, Join, JointRecord, LabelRecord, OriginalRecord, ParetoPoint,
    PicturesRecord, PieceGcodeRecord, PieceRecord, PinRecord, PlateGcodeRecord, Record, RestsOn,
    SettingsRecord, SlicedRecord, Slicing, SourceOverhang, SourceRecord, StepPins, StepRecord,
    SupportRecord,
};
use crate::decompose::{DecomposeConfig, Decomposition, Fidelity, Piece};
use crate::report::{
    EXPLODED_PICTURE, MODEL_PICTURE, assembly_steps, colour_hex, piece_colour, piece_file,
    piece_picture, pin_file,
};
use crate::slicer::GcodeStats;
use crate::slicer::Sliced;

/// Rounds for the record: enough digits for any use, stable text across runs.
fn r(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    let v = (x * k).round() / k;
    // −0.0 and 0.0 print differently; a record should not.
    if v == 0.0 { 0.0 } else { v }
}

fn vec3(v: DVec3, digits: i32) -> [f64; 3] {
    v.to_array().map(|x| r(x, digits))
}

/// Pairs of 0-based (piece, cut) as the record numbers them.
fn joins(pairs: &[(usize, usize)]) -> Vec<Join> {
    pairs
        .iter()
        .map(|&(piece, cut)| Join {
            piece: piece + 1,
            cut: cut + 1,
        })
        .collect()
}

impl Record {
    /// The record of decomposition `d` of `model`, read from `source_file` with `config`.
    pub fn new(
        d: &Decomposition,
        model: &str,
        source_file: &Path,
        config: &DecomposeConfig,
    ) -> Record {
        let best = d.source.overhang_best_pose_mm2;
        let reduction = if best > 0.0 {
            1.0 - d.overhang_mm2 / best
        } else {
            0.0
        };
        let mates: Vec<Vec<(usize, usize)>> = d.pieces.iter().map(|p| p.mates.clone()).collect();
        let volumes: Vec<f64> = d.pieces.iter().map(|p| p.volume_mm3).collect();
        let steps = assembly_steps(&mates, &volumes)
            .into_iter()
            .enumerate()
            .map(|(k, s)| StepRecord {
                step: k + 1,
                piece: s.piece + 1,
                pins: step_pins(d, s.piece, &s.joins),
                joins: joins(&s.joins),
            })
            .collect();
        let pareto = d
            .front
            .iter()
            .enumerate()
            .map(|(i, s)| ParetoPoint {
                cuts: s.fitness.cuts,
                overhang_mm2: r(s.fitness.overhang_mm2, 4),
                search_overhang_mm2: Some(r(s.search_fitness.overhang_mm2, 4)),
                feasible: s.fitness.is_feasible(),
                chosen: i == d.chosen_index,
                genome: s
                    .genome
                    .iter()
                    .flat_map(|c| c.iter().map(|&g| r(g, 15)))
                    .collect(),
            })
            .collect();
        let overhang = config.objective.pose.overhang;
        Record {
            source: SourceRecord {
                file: source_file
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                path: source_file
                    .is_file()
                    .then(|| std::path::absolute(source_file).ok())
                    .flatten()
                    .map(|p| p.to_string_lossy().into_owned()),
                triangles: d.source.triangles,
                volume_mm3: r(d.source.volume_mm3, 4),
                overhang_mm2: SourceOverhang {
                    as_given: r(d.source.overhang_as_given_mm2, 4),
                    best_pose: r(best, 4),
                },
                search_triangles: d.source.search_triangles,
                scout_triangles: d.source.scout_triangles,
                repair: d.source.repair.map(|rep| crate::mesh::RepairReport {
                    filled_area_mm2: r(rep.filled_area_mm2, 2),
                    ..rep
                }),
            },
            method: config.search.method,
            seed: config.search.seed,
            settings: SettingsRecord {
                max_cuts: config.search.max_cuts,
                cmaes_seeded: config.search.cmaes_seeded,
                population: config.search.population,
                generations: config.search.generations,
                search_triangles: match config.fidelity {
                    Fidelity::Triangles(n) => Some(n),
                    Fidelity::Ratio(_) => None,
                },
                simplify: match config.fidelity {
                    Fidelity::Ratio(r) => Some(r),
                    Fidelity::Triangles(_) => None,
                },
                critical_angle_deg: overhang.critical_angle_deg,
                bed_tolerance_mm: overhang.bed_tolerance_mm,
                min_piece_fraction: config.objective.min_piece_fraction,
                build_volume_mm: config.objective.pose.build_volume.map(|b| vec3(b, 6)),
                overhang_tolerance: config.overhang_tolerance,
                label_pieces: config.label_pieces,
                connectors: Some(config.connectors),
            },
            evaluations: d.evaluations,
            wall_s: r(d.wall_s, 3),
            cuts: d
                .cuts
                .iter()
                .map(|c| CutRecord {
                    point: vec3(c.point, 9),
                    normal: vec3(c.normal, 12),
                })
                .collect(),
            pieces: d
                .pieces
                .iter()
                .enumerate()
                .map(|(i, p)| piece(model, i, p))
                .collect(),
            steps,
            pareto,
            connectors: connectors(d),
            pins: d
                .connectors
                .pins
                .iter()
                .map(|p| PinRecord {
                    file: pin_file(p),
                    count: p.count,
                    diameter_mm: r(p.diameter_mm, 3),
                    length_mm: r(p.length_mm, 3),
                })
                .collect(),
            joints: d
                .connectors
                .joints
                .iter()
                .map(|j| JointRecord {
                    cut: j.cut + 1,
                    pieces: j.pieces.map(|i| i + 1),
                    area_mm2: r(j.area_mm2, 2),
                    connectors: j.connectors,
                })
                .collect(),
            pictures: PicturesRecord {
                model: MODEL_PICTURE.to_owned(),
                exploded: EXPLODED_PICTURE.to_owned(),
            },
            overhang_mm2: r(d.overhang_mm2, 4),
            feasible: d.feasible,
            reduction: r(reduction, 6),
            slicing: None,
        }
    }
}

/// The connectors of `d`, numbered from 1.
fn connectors(d: &Decomposition) -> Vec<ConnectorRecord> {
    d.connectors
        .connectors
        .iter()
        .enumerate()
        .map(|(k, c)| ConnectorRecord {
            id: k + 1,
            cut: c.cut + 1,
            pieces: c.pieces.map(|i| i + 1),
            position: vec3(c.position, 6),
            axis: vec3(c.axis, 12),
            diameter_mm: r(c.diameter_mm, 3),
            depth_mm: c.depth_mm.map(|x| r(x, 3)),
            clearance_mm: r(c.clearance_mm, 3),
            pin: d
                .connectors
                .pins
                .get(c.pin)
                .map(pin_file)
                .unwrap_or_default(),
        })
        .collect()
}

/// The pins to press into the pieces already in place before `piece` joins them
/// across `joins` (0-based), grouped by piece, cut and size.
fn step_pins(d: &Decomposition, piece: usize, joins: &[(usize, usize)]) -> Vec<StepPins> {
    let mut out: Vec<StepPins> = Vec::new();
    for &(other, cut) in joins {
        for c in &d.connectors.connectors {
            if c.cut != cut || !(c.pieces == [piece, other] || c.pieces == [other, piece]) {
                continue;
            }
            let pin = d
                .connectors
                .pins
                .get(c.pin)
                .map(pin_file)
                .unwrap_or_default();
            match out
                .iter_mut()
                .find(|s| s.into == other + 1 && s.cut == cut + 1 && s.pin == pin)
            {
                Some(s) => s.count += 1,
                None => out.push(StepPins {
                    count: 1,
                    diameter_mm: r(c.diameter_mm, 3),
                    pin,
                    into: other + 1,
                    cut: cut + 1,
                }),
            }
        }
    }
    out
}

/// Piece `i` (0-based) of `model`.
fn piece(model: &str, i: usize, p: &Piece) -> PieceRecord {
    // Row-major, as people and numpy read matrices.
    let to_model = p
        .to_model
        .transpose()
        .to_cols_array_2d()
        .map(|row| row.map(|x| r(x, 12)));
    let size = p.placed.aabb().map_or(DVec3::ZERO, |b| b.size());
    // Tilt against the model's own up, as it was designed and is pictured.
    let tilt = p.up.angle_between(DVec3::Z).to_degrees();
    PieceRecord {
        id: i + 1,
        file: piece_file(model, i),
        colour: colour_hex(piece_colour(i)),
        triangles: p.placed.face_count(),
        volume_mm3: r(p.volume_mm3, 4),
        overhang_mm2: r(p.overhang_mm2, 4),
        size_mm: vec3(size, 3),
        up: vec3(p.up, 9),
        tilt_deg: r(tilt, 2),
        rests_on: p
            .rests_on
            .map_or(RestsOn::Surface, |cut| RestsOn::Cut(cut + 1)),
        to_model,
        mates: joins(&p.mates),
        label: p.label.as_ref().map(|l| LabelRecord {
            text: l.text.clone(),
            cut: l.cut as usize + 1,
            height_mm: r(l.height_mm, 2),
            depth_mm: r(l.depth_mm, 3),
            recess_mm3: r(l.recess_mm3, 4),
        }),
        label_note: p.label_note.clone(),
        picture: piece_picture(i),
    }
}

/// Filament and time of one slice, as the record gives them.
fn figures(s: &GcodeStats) -> (f64, f64, Option<f64>) {
    (
        r(s.filament_mm, 2),
        r(s.filament_cm3(), 3),
        s.time_s.map(|t| r(t, 0)),
    )
}

impl Slicing {
    /// The section after slicing failed, with the reason in one line.
    pub fn failed(reason: &str) -> Slicing {
        Slicing::Failed {
            reason: reason.to_owned(),
        }
    }
}

impl From<&Sliced> for Slicing {
    fn from(sliced: &Sliced) -> Slicing {
        let pieces = sliced
            .pieces
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let (filament_mm, filament_cm3, time_s) = figures(&p.stats);
                PieceGcodeRecord {
                    piece: i + 1,
                    gcode: p.file.clone(),
                    filament_mm,
                    filament_cm3,
                    time_s,
                    support_cm3: p.with_support.as_ref().map(|s| r(s.support_cm3(), 3)),
                }
            })
            .collect();
        let plates = sliced
            .plates
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let (filament_mm, filament_cm3, time_s) = figures(&p.stats);
                PlateGcodeRecord {
                    plate: k + 1,
                    gcode: p.file.clone(),
                    pieces: p.pieces.iter().map(|i| i + 1).collect(),
                    pins: p.pins,
                    filament_mm,
                    filament_cm3,
                    time_s,
                }
            })
            .collect();
        let original = sliced.original.as_ref().map(|o| {
            let (filament_mm, filament_cm3, time_s) = figures(o);
            OriginalRecord {
                filament_mm,
                filament_cm3,
                time_s,
                support_cm3: r(o.support_cm3(), 3),
            }
        });
        let support = sliced.saving().map(|s| SupportRecord {
            support_before_cm3: r(s.support_before_cm3, 3),
            support_as_given_cm3: s.support_as_given_cm3.map(|v| r(v, 3)),
            support_after_cm3: r(s.support_after_cm3, 3),
            saving_cm3: r(s.saving_cm3, 3),
            saving_pct: r(s.saving_pct, 2),
            filament_before_cm3: r(s.filament_before_cm3, 3),
            filament_after_cm3: r(s.filament_after_cm3, 3),
            time_before_s: r(s.time_before_s, 0),
            time_after_s: r(s.time_after_s, 0),
        });
        Slicing::Ok(SlicedRecord {
            slicer: sliced.slicer.clone(),
            profile: sliced.profile.as_ref().map(|p| p.display().to_string()),
            wall_s: r(sliced.wall_s, 2),
            pieces,
            plates,
            original,
            support,
        })
    }
}
