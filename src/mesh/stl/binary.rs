//! Binary STL: its layout and its records.

use super::error::StlErrorKind;
use super::file::{StlFile, StlFormat};
use super::weld::Welder;

/// Binary STL: an 80-byte header, a u32 triangle count, then one 50-byte record per
/// triangle (normal, three corners, a u16 attribute).
pub(super) const HEADER_BYTES: usize = 80;
pub(super) const PREFIX_BYTES: usize = 84;
pub(super) const RECORD_BYTES: usize = 50;

/// Decodes `declared` records; the caller has checked that the bytes hold them all.
pub(super) fn parse_binary(bytes: &[u8], declared: u32) -> Result<StlFile, StlErrorKind> {
    let mut weld = Welder::with_capacity(declared as usize);
    let records = bytes[PREFIX_BYTES..].chunks_exact(RECORD_BYTES);
    for rec in records.take(declared as usize) {
        // The stored normal (bytes 0..12) is ignored: exporters often write zeros or
        // garbage there, and the winding says which side is out.
        let f = |o: usize| f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
        let corner = |k: usize| [f(12 + 12 * k), f(16 + 12 * k), f(20 + 12 * k)];
        weld.add([corner(0), corner(1), corner(2)])?;
    }
    weld.finish(StlFormat::Binary)
}
