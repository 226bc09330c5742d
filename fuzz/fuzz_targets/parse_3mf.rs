//! Any bytes as a 3MF: reading never panics, never runs away, and what it returns is a
//! mesh. Half the inputs are whole packages; the other half are a model part put into
//! a valid package, so that the XML reader is reached by most inputs.
#![no_main]

use std::io::Write;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let bytes = if mode % 2 == 0 {
        rest.to_vec()
    } else {
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let stored = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        zip.start_file("3D/3dmodel.model", stored).unwrap();
        zip.write_all(rest).unwrap();
        zip.finish().unwrap().into_inner()
    };
    let Ok(surface) = cleave::input::read_surface(&bytes, "fuzz.3mf") else {
        return;
    };
    let mesh = &surface.mesh;
    assert!(!mesh.is_empty());
    assert!(mesh.vertices().iter().all(|v| v.is_finite()));
    let _ = cleave::mesh::topology(mesh);
});
