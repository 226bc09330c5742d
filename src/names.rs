//! Names derived from a user's file name, kept within what a file system allows.
//!
//! A result folder `<model>/` gets hidden temporary siblings (`.<model>.<pid>-<n>.partial`),
//! pieces `<model>-NN.stl` and G-code `<model>-plate-N.gcode`; a failed input gets
//! `<name>.error.txt` and `<name>.result/`. Each must fit in 255 bytes, so long names
//! are shortened up front, once, where they are derived.

/// Longest result name (bytes): leaves room for every sibling and file derived from it.
pub const MAX_RESULT_NAME: usize = 150;

/// Longest file name kept in `failed/` (bytes): leaves room for `.error.txt`, a `-NN`
/// suffix and the temporary name the note is written under.
pub const MAX_FAILED_NAME: usize = 200;

/// Bytes of the hash that keeps two shortened names apart.
const HASH_HEX: usize = 8;

/// The result folder's name for a model's file stem: the stem itself, or when longer
/// than [`MAX_RESULT_NAME`] its start and a short hash of the whole.
pub fn result_name(stem: &str) -> String {
    shorten(stem, "", MAX_RESULT_NAME)
}

/// The result folder's name for a model file: its stem, as [`result_name`] gives it.
pub fn result_name_of(path: &std::path::Path) -> String {
    path.file_stem()
        .map_or_else(|| "model".into(), |s| result_name(&s.to_string_lossy()))
}

/// A file name that fits in `max` bytes, keeping its extension (see [`result_name`]).
pub fn file_name_within(name: &str, max: usize) -> String {
    match name.rfind('.') {
        Some(i) if i > 0 && name.len() - i <= 16 => shorten(&name[..i], &name[i..], max),
        _ => shorten(name, "", max),
    }
}

/// The file that model `object` of a 3MF placing several, `<stem>.3mf`, becomes a
/// job as: `<stem>-<object>.3mf`, within a file name's 255 bytes (object names can be
/// long). The daemon's inbox and the shared queue name them alike.
pub fn split_model_file(stem: &str, object: &str) -> String {
    file_name_within(&format!("{stem}-{object}.3mf"), 255)
}

fn shorten(stem: &str, ext: &str, max: usize) -> String {
    if stem.len() + ext.len() <= max {
        return format!("{stem}{ext}");
    }
    let keep = max.saturating_sub(ext.len() + HASH_HEX + 1);
    let mut cut = keep.min(stem.len());
    while !stem.is_char_boundary(cut) {
        cut -= 1;
    }
    let hash = fnv1a32(stem.as_bytes());
    format!("{}-{hash:0width$x}{ext}", &stem[..cut], width = HASH_HEX)
}

/// FNV-1a: stable across runs and builds, which `std`'s hasher does not promise.
fn fnv1a32(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0x811c_9dc5, |h, &b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_names_are_kept() {
        assert_eq!(result_name("bunny"), "bunny");
        assert_eq!(file_name_within("bunny.stl", 200), "bunny.stl");
    }

    #[test]
    fn long_names_keep_their_start_and_extension_and_stay_apart() {
        let a = "L".repeat(242);
        let b = format!("{}M", "L".repeat(241));
        let (ra, rb) = (result_name(&a), result_name(&b));
        assert_eq!(ra.len(), MAX_RESULT_NAME);
        assert!(ra.starts_with(&"L".repeat(100)));
        assert_ne!(ra, rb);
        assert_eq!(ra, result_name(&a), "the same name shortens the same way");
        let f = file_name_within(&format!("{a}.stl"), MAX_FAILED_NAME);
        assert_eq!(f.len(), MAX_FAILED_NAME);
        assert!(f.ends_with(".stl"));
        // Multi-byte characters are never split.
        let u = "é".repeat(200);
        assert!(result_name(&u).len() <= MAX_RESULT_NAME);
    }
}
