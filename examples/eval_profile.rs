//! Profiling and regression aid for the fitness evaluation (issue 13).
//!
//! `eval_profile loop MODEL N`: scores the first N of the bench's random genomes once
//! each (the loop to run under callgrind).
//! `eval_profile poses MODEL N`: prints, for every piece of the first N genomes and for
//! the model itself, the best stable pose (up vector and overhang, full precision), so
//! two builds can be compared line by line.
//! `eval_profile build MODEL N`: on the model's lower half (cut at its centre), the
//! time of building the overhang evaluator and of one query.
use cleave::mesh::read_stl;
use cleave::printability::{PoseOptions, best_pose};
use cleave::search::nsga2::random_genome;
use cleave::search::{Objective, ObjectiveConfig, rng};

fn main() {
    let mut args = std::env::args().skip(1);
    let mode = args.next().expect("mode: loop | poses");
    let path = args.next().expect("model");
    let n: u64 = args.next().map_or(200, |s| s.parse().expect("count"));
    let mesh = read_stl(std::path::Path::new(&path)).expect("read").mesh;
    let mesh = cleave::mesh::into_solid(mesh).expect("solid");
    let frame = mesh.aabb().expect("empty");
    let obj = Objective::new(
        mesh.clone(),
        frame,
        mesh.signed_volume(),
        ObjectiveConfig {
            // `JOINT_RADIUS=3.25` scores as the default decomposition does with connectors.
            joint_radius_mm: std::env::var("JOINT_RADIUS")
                .ok()
                .map(|r| r.parse().expect("radius")),
            ..ObjectiveConfig::default()
        },
    );
    let genomes: Vec<_> = (0..n)
        .map(|i| random_genome(&mut rng::stream(7, 0, i), 6))
        .collect();
    match mode.as_str() {
        "loop" => {
            let (mut sum, mut violation) = (0.0, 0.0);
            for g in &genomes {
                let f = obj.evaluate(g);
                sum += f.overhang_mm2;
                violation += f.violation;
            }
            println!("{sum} {violation:e}");
        }
        "poses" => {
            let opts = PoseOptions::default();
            let show = |tag: String, m: &cleave::mesh::Mesh| match best_pose(m, &opts) {
                Ok(p) => println!(
                    "{tag} {} {:e} {:e} {:e} {:e} {:e} {}",
                    m.face_count(),
                    p.overhang_mm2,
                    p.contact_area_mm2,
                    p.up.x,
                    p.up.y,
                    p.up.z,
                    p.stable
                ),
                Err(e) => println!("{tag} {} error {e}", m.face_count()),
            };
            show("model".into(), &mesh);
            for (i, g) in genomes.iter().enumerate() {
                match obj.score(g) {
                    Ok(s) => {
                        for (k, p) in s.pieces.iter().enumerate() {
                            show(format!("{i}.{k}"), &p.mesh);
                        }
                    }
                    Err(e) => println!("{i} broken {e}"),
                }
            }
        }
        "build" => {
            use cleave::mesh::{Plane, Split, snap_tolerance, split};
            use cleave::printability::{OverhangEvaluator, OverhangOptions};
            let mid = Plane::new(frame.center(), glam::DVec3::Z).expect("plane");
            let Ok(Split::Both { negative, .. }) = split(&mesh, &mid, 0, snap_tolerance(&mesh))
            else {
                panic!("the centre plane does not split the model")
            };
            let half = negative.with_enclosed_vertices();
            let opts = OverhangOptions::default();
            let time = |what: &str, f: &mut dyn FnMut(usize)| {
                let start = std::time::Instant::now();
                for i in 0..n as usize {
                    f(i);
                }
                let each = start.elapsed().as_secs_f64() / n as f64;
                println!("{what}: {:.2} µs", each * 1e6);
            };
            println!("{} faces", half.face_count());
            time("build", &mut |_| {
                std::hint::black_box(OverhangEvaluator::new(&half, &opts));
            });
            let eval = OverhangEvaluator::new(&half, &opts);
            time("query", &mut |i| {
                let (a, z) = (i as f64 * 2.4, 1.0 - 2.0 * ((i % 64) as f64 + 0.5) / 64.0);
                let r = (1.0 - z * z).sqrt();
                std::hint::black_box(eval.area(glam::DVec3::new(r * a.cos(), r * a.sin(), z)));
            });
        }
        _ => panic!("unknown mode {mode}"),
    }
}
