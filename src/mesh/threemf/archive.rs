//! The zip side of a package: finding a part by name, and its bytes inflated within
//! the limit. The declared size is checked first; the bytes that come through are
//! counted too, so a header that lies does not matter.

use std::io::{Cursor, Read};

use zip::ZipArchive;

use super::{Limits, ThreeMfError};

/// The index of the entry named `name` (letter case and a leading `/` aside).
pub(super) fn find(zip: &ZipArchive<Cursor<&[u8]>>, name: &str) -> Option<usize> {
    let name = name.trim_start_matches('/');
    // Names are listed in index order.
    zip.file_names()
        .position(|n| n.is_ok_and(|n| n.trim_start_matches('/').eq_ignore_ascii_case(name)))
}

/// A part's bytes, refusing one that inflates beyond the limit.
pub(super) fn read_limited(
    zip: &mut ZipArchive<Cursor<&[u8]>>,
    index: usize,
    part: &str,
    limits: &Limits,
) -> Result<Vec<u8>, ThreeMfError> {
    let mut bytes = Vec::new();
    open_limited(zip, index, part, limits, |r| {
        r.read_to_end(&mut bytes).map(|_| ())
    })?;
    Ok(bytes)
}

/// Runs `f` on the part's inflated bytes, cut off (and refused) past the limit.
pub(super) fn open_limited<T>(
    zip: &mut ZipArchive<Cursor<&[u8]>>,
    index: usize,
    part: &str,
    limits: &Limits,
    f: impl FnOnce(&mut Limited<'_>) -> std::io::Result<T>,
) -> Result<T, ThreeMfError> {
    let too_large = || ThreeMfError::PartTooLarge {
        part: part.to_owned(),
        limit: limits.max_part_bytes,
    };
    let unpack = |e: &dyn std::fmt::Display| ThreeMfError::Unpack {
        part: part.to_owned(),
        reason: e.to_string(),
    };
    let mut file = zip.by_index(index).map_err(|e| unpack(&e))?;
    if file.size() > limits.max_part_bytes {
        return Err(too_large());
    }
    let mut limited = Limited {
        inner: &mut file,
        left: limits.max_part_bytes,
        exceeded: false,
    };
    let result = f(&mut limited);
    if limited.exceeded {
        return Err(too_large());
    }
    result.map_err(|e| unpack(&e))
}

/// A reader that fails once more than `left` bytes came through (a zip bomb).
pub(super) struct Limited<'a> {
    inner: &'a mut dyn Read,
    left: u64,
    exceeded: bool,
}

impl Read for Limited<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n as u64 > self.left {
            self.exceeded = true;
            return Err(std::io::Error::other("the part inflates beyond the limit"));
        }
        self.left -= n as u64;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use std::io::Read;

    use super::Limited;

    #[test]
    fn the_limited_reader_stops_past_its_limit() {
        // zip 9 already stops at an entry's declared size; this guard does not lean on it.
        let mut endless = std::io::repeat(b' ').take(5000);
        let mut limited = Limited {
            inner: &mut endless,
            left: 1000,
            exceeded: false,
        };
        let mut out = Vec::new();
        assert!(limited.read_to_end(&mut out).is_err());
        assert!(limited.exceeded);
        assert!(out.len() <= 1000, "{}", out.len());
        let mut short = std::io::repeat(b' ').take(1000);
        let mut limited = Limited {
            inner: &mut short,
            left: 1000,
            exceeded: false,
        };
        assert_eq!(limited.read_to_end(&mut Vec::new()).unwrap(), 1000);
    }
}
