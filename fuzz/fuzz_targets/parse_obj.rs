//! Any bytes as OBJ text: reading never panics, and what it returns is a mesh whose
//! every face names three distinct corners it has.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(surface) = cleave::input::read_surface(data, "fuzz.obj") else {
        return;
    };
    let mesh = &surface.mesh;
    assert!(!mesh.is_empty());
    let n = mesh.vertices().len() as u32;
    assert!(
        mesh.faces()
            .iter()
            .all(|f| f.iter().all(|&v| v < n) && f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
    );
    let _ = cleave::mesh::topology(mesh);
});
