//! Binary STL output.

use std::io::{self, BufWriter, Write};
use std::path::Path;

use super::binary::{HEADER_BYTES, RECORD_BYTES};
use crate::mesh::Mesh;

/// Written into the header of our files; it must not start with "solid", which would
/// make naive readers take the file for ASCII.
const OUR_HEADER: &[u8] = b"binary STL written by cleave";

/// Writes `mesh` as binary STL, atomically: a crash leaves the old file or the new one,
/// never half of one.
pub fn write_stl(path: &Path, mesh: &Mesh) -> io::Result<()> {
    crate::atomic::write_with(path, |file| write_stl_to(file, mesh))
}

/// Writes `mesh` as binary STL (f32) with per-face normals computed from the geometry.
pub fn write_stl_to(w: &mut impl Write, mesh: &Mesh) -> io::Result<()> {
    let count = u32::try_from(mesh.face_count()).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            "too many faces for a binary STL",
        )
    })?;
    // A finite f64 beyond f32's range would be written as infinity: an unreadable file.
    if mesh.vertices().iter().any(|v| !v.as_vec3().is_finite()) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "a vertex coordinate is beyond the range of f32",
        ));
    }
    let mut w = BufWriter::new(w);
    let mut header = [0u8; HEADER_BYTES];
    header[..OUR_HEADER.len()].copy_from_slice(OUR_HEADER);
    w.write_all(&header)?;
    w.write_all(&count.to_le_bytes())?;
    for f in 0..mesh.face_count() {
        let [a, b, c] = mesh.triangle(f);
        let normal = (b - a).cross(c - a).normalize_or_zero();
        let mut rec = [0u8; RECORD_BYTES];
        for (k, v) in [normal, a, b, c].into_iter().enumerate() {
            for (j, x) in v.as_vec3().to_array().into_iter().enumerate() {
                let o = 12 * k + 4 * j;
                rec[o..o + 4].copy_from_slice(&x.to_le_bytes());
            }
        }
        w.write_all(&rec)?;
    }
    w.flush()
}
