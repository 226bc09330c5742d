use std::path::PathBuf;

use cleave::mesh::{Mesh, into_solid, read_stl};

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

/// The bundled sample model, present in every checkout.
pub fn sample() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("samples/bunny_10pct.stl")
}
