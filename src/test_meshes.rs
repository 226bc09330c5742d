//! The shared test meshes, loaded the one way every unit test uses.
//!
//! They live beside the repository, in `../shared/meshes`. On a developer's machine
//! without that folder a test that needs them is skipped and says so (`SKIPPED` on
//! stderr); where `CLEAVE_REQUIRE_SHARED` is set (CI) a missing folder fails the test,
//! so a suite that lost its meshes cannot pass by testing nothing. A folder that is
//! there but holds no such file, or a file that does not parse, always fails.

use std::path::PathBuf;

use crate::mesh::{Mesh, into_solid, read_stl};

/// The variable that turns a missing folder from a skip into a failure.
const REQUIRE: &str = "CLEAVE_REQUIRE_SHARED";

/// The shared mesh folder, or `None` (after saying so) when it is absent and not required.
pub(crate) fn dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/meshes");
    if dir.is_dir() {
        return Some(dir);
    }
    assert!(
        std::env::var_os(REQUIRE).is_none(),
        "{REQUIRE} is set but {} is missing",
        dir.display()
    );
    eprintln!("SKIPPED: {} not found", dir.display());
    None
}

/// The mesh in `REL` under the shared folder, as read (e.g. `decimated/bunny_10pct.stl`).
pub(crate) fn load(rel: &str) -> Option<Mesh> {
    let path = dir()?.join(rel);
    let file = read_stl(&path).unwrap_or_else(|e| panic!("test mesh {rel}: {e}"));
    Some(file.mesh)
}

/// A synthetic shape from `synthetic/NAME.stl`, as read.
pub(crate) fn synthetic(name: &str) -> Option<Mesh> {
    load(&format!("synthetic/{name}.stl"))
}

/// A synthetic shape made a solid (closed, outward), as the pipeline hands it on.
pub(crate) fn synthetic_solid(name: &str) -> Option<Mesh> {
    let mesh = synthetic(name)?;
    Some(into_solid(mesh).unwrap_or_else(|e| panic!("test mesh {name}: {e}")))
}
