//! How faithfully a simplified mesh ranks decompositions as the full mesh does, by size.
//!
//! `cargo run --release --example fidelity -- MODEL.stl [SIZES]`: scores one grid of
//! single cuts (directions × offsets) and random two- and three-cut genomes on the full
//! mesh and on copies simplified to each size (triangles), and prints, per size, the
//! Spearman rank correlation with the full mesh's figures, and the regret: how much
//! more overhang (on the full mesh) the search mesh's best candidate leaves than the
//! full mesh's best, over all candidates and among the 1-cut ones; then the same within
//! the neighbourhoods (σ = 0.01 in gene units) of the best three 1-cut and the best
//! three multi-cut genomes: what a local search must rank right.
use cleave::mesh::{read_stl, simplify};
use cleave::search::nsga2::random_genome;
use cleave::search::{CutGenome, Objective, ObjectiveConfig, cut_genes, rng};
use glam::DVec3;
use rayon::prelude::*;

fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    for (k, &i) in idx.iter().enumerate() {
        r[i] = k as f64;
    }
    r
}

fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let d2: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - y) * (x - y)).sum();
    1.0 - 6.0 * d2 / (n * (n * n - 1.0))
}

fn main() {
    let path = std::env::args().nth(1).expect("model");
    let sizes: Vec<usize> = std::env::args()
        .nth(2)
        .unwrap_or_else(|| "1000,2000,4000,8000,16000".into())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let mesh = read_stl(std::path::Path::new(&path)).unwrap().mesh;
    let mesh = cleave::mesh::into_solid(mesh).unwrap();
    let frame = mesh.aabb().unwrap();
    let vol = mesh.signed_volume();
    let mut genomes: Vec<CutGenome> = Vec::new();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..60 {
        let z = 1.0 - (i as f64 + 0.5) / 60.0;
        let r = (1.0 - z * z).sqrt();
        let t = golden * i as f64;
        let n = DVec3::new(r * t.cos(), r * t.sin(), z);
        for k in 1..8 {
            let p = frame.min + frame.size() * (k as f64 / 8.0);
            let p = frame.center() + n * n.dot(p - frame.center());
            genomes.push(vec![cut_genes(p, n, &frame)]);
        }
    }
    let ones = genomes.len();
    for i in 0..200 {
        let mut g = random_genome(&mut rng::stream(11, 0, i), 3);
        if g.len() == 1 {
            g.extend(random_genome(&mut rng::stream(12, 0, i), 1));
        }
        genomes.push(g);
    }
    let score = |m: &cleave::mesh::Mesh, genomes: &[CutGenome]| -> Vec<f64> {
        let obj = Objective::new(m.clone(), frame, vol, ObjectiveConfig::default());
        genomes
            .par_iter()
            .map(|g| {
                let f = obj.evaluate(g);
                if f.is_feasible() { f.overhang_mm2 } else { 1e9 }
            })
            .collect()
    };
    let base = score(&mesh, &genomes);
    // Neighbourhoods of the best few: what a local search must rank right.
    let mut order: Vec<usize> = (0..genomes.len()).collect();
    order.sort_by(|&a, &b| base[a].total_cmp(&base[b]));
    let hoods: Vec<usize> = order
        .iter()
        .copied()
        .filter(|&i| i < ones)
        .take(3)
        .chain(order.iter().copied().filter(|&i| i >= ones).take(3))
        .collect();
    let hood_start = genomes.len();
    for (h, &i) in hoods.iter().enumerate() {
        for j in 0..60u64 {
            let mut r = rng::stream(13, h as u64, j);
            let g: CutGenome = genomes[i]
                .iter()
                .map(|c| c.map(|x| (x + 0.01 * rng::normal(&mut r)).clamp(0.0, 1.0)))
                .collect();
            genomes.push(g);
        }
    }
    let genomes = genomes;
    let full = score(&mesh, &genomes);
    let best = |v: &[f64], range: std::ops::Range<usize>| {
        range.min_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap()
    };
    let full_best = full[best(&full, 0..full.len())];
    let full_best1 = full[best(&full, 0..ones)];
    println!(
        "{path}: {} triangles, {} genomes; full best {full_best:.1}, 1-cut {full_best1:.1}",
        mesh.face_count(),
        genomes.len()
    );
    for &n in &sizes {
        if n >= mesh.face_count() {
            continue;
        }
        let t = std::time::Instant::now();
        let s = simplify(&mesh, n as f64 / mesh.face_count() as f64);
        let v = score(&s.mesh, &genomes);
        let keep: Vec<usize> = (0..v.len())
            .filter(|&i| full[i] < 1e9 && v[i] < 1e9)
            .collect();
        let a: Vec<f64> = keep.iter().map(|&i| full[i]).collect();
        let b: Vec<f64> = keep.iter().map(|&i| v[i]).collect();
        let regret = full[best(&v, 0..v.len())] - full_best;
        let mut local = Vec::new();
        let mut local_regret = Vec::new();
        for h in 0..hoods.len() {
            let r = hood_start + 60 * h..hood_start + 60 * (h + 1);
            let a: Vec<f64> = r.clone().map(|i| full[i]).collect();
            let b: Vec<f64> = r.clone().map(|i| v[i]).collect();
            local.push(spearman(&a, &b));
            local_regret.push(full[best(&v, r.clone())] - full[best(&full, r)]);
        }
        let local_line = format!(
            "      local spearman {:?}  local regret {:?}",
            local
                .iter()
                .map(|x| (x * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            local_regret
                .iter()
                .map(|x| (x * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
        let regret1 = full[best(&v, 0..ones)] - full_best1;
        println!(
            "  {:>6} tris (asked {n}): spearman {:.3}  regret {:.1} mm²  1-cut regret {:.1} mm²  ({:.1} s)",
            s.mesh.face_count(),
            spearman(&a, &b),
            regret,
            regret1,
            t.elapsed().as_secs_f64()
        );
        println!("{local_line}");
    }
}
