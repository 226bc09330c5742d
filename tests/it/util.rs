use std::path::PathBuf;

use cleave::mesh::{Mesh, into_solid, read_stl};
use glam::DVec3;

/// `../shared/meshes`, where the project's test meshes live.
pub fn shared_meshes() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes");
    if dir.is_dir() {
        return Some(dir);
    }
    // CI always has them: there a missing folder is a failure, not a skip.
    assert!(
        std::env::var_os("CLEAVE_REQUIRE_SHARED").is_none(),
        "CLEAVE_REQUIRE_SHARED is set but {} is missing",
        dir.display()
    );
    eprintln!("SKIPPED: {} not found", dir.display());
    None
}

/// Every STL under the shared folder: the six models, their decimations, the synthetic shapes.
pub fn all_shared_stls() -> Vec<PathBuf> {
    let Some(dir) = shared_meshes() else {
        return Vec::new();
    };
    let mut files = Vec::new();
    for sub in ["", "decimated", "synthetic"] {
        let mut here: Vec<PathBuf> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "stl"))
            .collect();
        here.sort();
        files.extend(here);
    }
    assert!(
        files.len() >= 20,
        "expected the shared meshes, found {}",
        files.len()
    );
    files
}

/// Loads a shared mesh as a solid, e.g. `synthetic/mushroom.stl`.
pub fn solid(rel: &str) -> Option<Mesh> {
    let path = shared_meshes()?.join(rel);
    let file = read_stl(&path).unwrap_or_else(|e| panic!("{e}"));
    Some(into_solid(file.mesh).unwrap())
}

/// The names in `dir`, sorted (none when it is missing).
pub fn names(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| {
            r.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The bundled sample model, present in every checkout.
pub fn sample() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("samples/bunny_10pct.stl")
}

/// A closed box from `lo` to `hi`, wound outward: 8 corners, 12 faces.
pub fn cuboid(lo: DVec3, hi: DVec3) -> Mesh {
    let v: Vec<DVec3> = (0..8)
        .map(|i| {
            DVec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect();
    let quads = [
        [0, 2, 3, 1], // z = lo, facing down
        [4, 5, 7, 6], // z = hi
        [0, 1, 5, 4], // y = lo
        [2, 6, 7, 3], // y = hi
        [0, 4, 6, 2], // x = lo
        [1, 3, 7, 5], // x = hi
    ];
    let f = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    let m = Mesh::new(v, f).unwrap();
    assert!(m.signed_volume() > 0.0);
    m
}

/// A closed torus lying flat (axis along z), wound outward: the underside of its tube
/// overhangs, so it is a model the search has work on.
pub fn torus(big: f64, small: f64, around: u32, across: u32) -> Mesh {
    let tau = std::f64::consts::TAU;
    let mut v = Vec::new();
    for i in 0..around {
        let u = tau * f64::from(i) / f64::from(around);
        for j in 0..across {
            let w = tau * f64::from(j) / f64::from(across);
            let r = big + small * w.cos();
            v.push(DVec3::new(
                r * u.cos(),
                r * u.sin(),
                small * w.sin() + small,
            ));
        }
    }
    let at = |i: u32, j: u32| (i % around) * across + (j % across);
    let mut f = Vec::new();
    for i in 0..around {
        for j in 0..across {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            f.push([a, b, c]);
            f.push([a, c, d]);
        }
    }
    let mut m = Mesh::new(v, f).unwrap();
    if m.signed_volume() < 0.0 {
        m.flip_winding();
    }
    m
}
