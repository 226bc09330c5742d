//! Brute-force scan of single cuts: an upper bound on what a one-cut search can reach.
use cleave::mesh::read_stl;
use cleave::search::{Objective, ObjectiveConfig, cut_genes};
use glam::DVec3;
use rayon::prelude::*;

fn main() {
    let path = std::env::args().nth(1).expect("model");
    let dirs: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(600);
    let offs: usize = std::env::args()
        .nth(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(30);
    let mesh = read_stl(std::path::Path::new(&path)).unwrap().mesh;
    let mesh = cleave::mesh::into_solid(mesh).unwrap();
    let frame = mesh.aabb().unwrap();
    let vol = mesh.signed_volume();
    let obj = Objective::new(mesh.clone(), frame, vol, ObjectiveConfig::default());
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut cands = Vec::new();
    for i in 0..dirs {
        let z = 1.0 - (i as f64 + 0.5) / dirs as f64; // hemisphere z in (0,1]
        let r = (1.0 - z * z).sqrt();
        let t = golden * i as f64;
        let n = DVec3::new(r * t.cos(), r * t.sin(), z);
        let (lo, hi) = mesh
            .vertices()
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), v| {
                (a.min(v.dot(n)), b.max(v.dot(n)))
            });
        for j in 1..offs {
            let d = lo + (hi - lo) * j as f64 / offs as f64;
            let p = frame.center();
            let p = p + n * (d - p.dot(n));
            cands.push(cut_genes(p, n, &frame));
        }
    }
    let mut res: Vec<(f64, [f64; 5])> = cands
        .par_iter()
        .map(|c| {
            let f = obj.evaluate(&[*c]);
            let v = if f.violation > 0.0 {
                f64::INFINITY
            } else {
                f.overhang_mm2
            };
            (v, *c)
        })
        .collect();
    res.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (v, c) in res.iter().take(15) {
        println!("{v:.2} {:?}", c);
    }
    let f = |x: &[f64]| {
        let g = obj.evaluate(&cleave::search::genome_from_genes(x));
        if g.violation > 0.0 {
            1e9 + g.violation
        } else {
            g.overhang_mm2
        }
    };
    let mut best = f64::INFINITY;
    for (i, (_, c)) in res.iter().take(30).enumerate() {
        for sigma in [0.003, 0.02] {
            let mut es = cleave::search::CmaEs::new(c.to_vec(), sigma, Default::default());
            es.run(i as u64, f);
            let (x, v) = es.best().unwrap();
            if v < best {
                best = v;
            }
            println!(
                "refined #{i} s{sigma}: {v:.2} evals {} {:?}",
                es.evaluations(),
                x
            );
        }
    }
    println!("best {best:.2}");
}
