//! Any bytes: `parse_stl` returns Ok or Err, never panics, and what it returns is sound.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(file) = cleave::mesh::parse_stl(data) else {
        return;
    };
    let mesh = &file.mesh;
    let _ = cleave::mesh::topology(mesh);
    assert!(!mesh.is_empty());
    assert_eq!(mesh.face_count() + file.degenerate_dropped, file.facets);
    assert!(
        mesh.faces()
            .iter()
            .all(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
    );
    // Positions came from f32, so writing and reading again must give the same mesh.
    let mut bytes = Vec::new();
    cleave::mesh::write_stl_to(&mut bytes, mesh).expect("write to memory");
    let again = cleave::mesh::parse_stl(&bytes).expect("our own output parses");
    assert_eq!(&again.mesh, mesh);
});
