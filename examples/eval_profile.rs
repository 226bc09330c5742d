//! Profiling and regression aid for the fitness evaluation (issue 13).
//!
//! `eval_profile loop MODEL N`: scores the first N of the bench's random genomes once
//! each (the loop to run under callgrind).
//! `eval_profile poses MODEL N`: prints, for every piece of the first N genomes and for
//! the model itself, the best stable pose (up vector and overhang, full precision), so
//! two builds can be compared line by line.
//! `eval_profile build MODEL N`: on the model's lower half (cut at its centre), the
//! time of building the overhang evaluator and of one query.
//! `eval_profile polish MODEL N GENES`: N polishes of the chosen solution's kind
//! (30 generations, σ 0.02) from the comma-separated GENES, timed.
//! `eval_profile near MODEL N GENES`: scores N genomes a polish's step (σ 0.02) around
//! the comma-separated GENES, as the chosen solution's polish does, and times them.
//! `eval_profile band MODEL N GENES`: the share of the faces that N batches of eight
//! planes around GENES cross, at each of a polish's step sizes (the band `near.rs` cuts).
use cleave::mesh::read_stl;
use cleave::printability::{PoseOptions, best_pose};
use cleave::search::nsga2::random_genome;
use cleave::search::{Objective, ObjectiveConfig, rng};

fn main() {
    let mut args = std::env::args().skip(1);
    let mode = args
        .next()
        .expect("mode: loop | poses | build | polish | near | band");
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
        "polish" => {
            let genes = parse_genes(args.next());
            let start_genome = cleave::search::genome_from_genes(&genes);
            let obj = obj.with_memo(None);
            let config = cleave::search::PolishConfig {
                iterations: 30,
                evaluations: cleave::search::POLISH_EVALUATIONS,
                sigma: 0.02,
                tol_fun_mm2: 1e-2,
            };
            let start = std::time::Instant::now();
            let mut spent = 0;
            let mut archive = cleave::search::Archive::default();
            for i in 0..n {
                spent += cleave::search::polish(&obj, &start_genome, i, &config, &mut archive);
            }
            let s = start.elapsed().as_secs_f64();
            println!(
                "{:.3} s a polish, {spent} evaluations, {:.3} ms each, best {:?}",
                s / n as f64,
                1e3 * s / spent as f64,
                archive.best_overhang()
            );
        }
        "near" => {
            let genes = parse_genes(args.next());
            let mut stream = rng::stream(7, 1, 0);
            let near: Vec<_> = (0..n).map(|_| moved(&genes, 0.02, &mut stream)).collect();
            let start = std::time::Instant::now();
            let sum: f64 = near.iter().map(|g| obj.evaluate(g).overhang_mm2).sum();
            let each = start.elapsed().as_secs_f64() / n as f64;
            println!("{:.3} ms each, sum {sum}", each * 1e3);
        }
        "band" => {
            let genes = parse_genes(args.next());
            let mut stream = rng::stream(7, 1, 0);
            for sigma in [0.02, 0.01, 0.005, 0.0025] {
                let mut band = 0usize;
                for _ in 0..n {
                    let planes: Vec<_> = (0..8)
                        .map(|_| {
                            cleave::search::cut_plane(&moved(&genes, sigma, &mut stream)[0], &frame)
                        })
                        .collect();
                    band += (0..mesh.face_count())
                        .filter(|&f| {
                            let t = mesh.triangle(f);
                            let s: Vec<bool> = planes
                                .iter()
                                .flat_map(|p| t.iter().map(move |v| p.signed_distance(*v) < 0.0))
                                .collect();
                            s.iter().any(|&x| x != s[0])
                        })
                        .count();
                }
                println!(
                    "sigma {sigma}: band {:.1} % of {} faces",
                    100.0 * band as f64 / (n as f64 * mesh.face_count() as f64),
                    mesh.face_count()
                );
            }
        }
        _ => panic!("unknown mode {mode}"),
    }
}

/// The comma-separated genes of a mode's argument.
fn parse_genes(arg: Option<String>) -> Vec<f64> {
    arg.expect("genes")
        .split(',')
        .map(|g| g.parse().expect("gene"))
        .collect()
}

/// `genes` moved by a normal step of `sigma` in every gene, as a genome.
fn moved(
    genes: &[f64],
    sigma: f64,
    stream: &mut rand_chacha::ChaCha8Rng,
) -> cleave::search::CutGenome {
    let moved: Vec<f64> = genes
        .iter()
        .map(|g| (g + sigma * rng::normal(stream)).clamp(0.0, 1.0))
        .collect();
    cleave::search::genome_from_genes(&moved)
}
