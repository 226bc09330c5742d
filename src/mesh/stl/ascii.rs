//! ASCII STL: `solid … endsolid` blocks read with stl_io, and the line of any error
//! found again, since stl_io does not say it.

use std::io::{self, Cursor};

use super::error::StlErrorKind;
use super::file::{StlFile, StlFormat};
use super::weld::Welder;

/// Where an ASCII STL starts: after an optional BOM and whitespace, a `solid` keyword
/// followed by whitespace or the end. Returns its offset and the lines skipped before it.
pub(super) fn ascii_start(bytes: &[u8]) -> Option<(usize, usize)> {
    let body = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let ws = body.iter().take_while(|b| b.is_ascii_whitespace()).count();
    let rest = &body[ws..];
    let after = rest.strip_prefix(b"solid")?;
    if after.first().is_some_and(|b| !b.is_ascii_whitespace()) {
        return None;
    }
    let skipped = body[..ws].iter().filter(|&&b| b == b'\n').count();
    Some((bytes.len() - rest.len(), skipped))
}

/// Parses ASCII text that starts with `solid`. A file may hold several solids one after
/// another (some exporters write one per part); they all go into one mesh.
pub(super) fn parse_ascii(text: &[u8], skipped_lines: usize) -> Result<StlFile, StlErrorKind> {
    let mut weld = Welder::default();
    let mut pos = 0;
    let mut line = skipped_lines + 1;
    loop {
        let (len, lines) = solid_block(&text[pos..]);
        parse_solid(&text[pos..pos + len], line, &mut weld)?;
        pos += len;
        line += lines;
        let ws = text[pos..]
            .iter()
            .take_while(|b| b.is_ascii_whitespace())
            .count();
        line += text[pos..pos + ws].iter().filter(|&&b| b == b'\n').count();
        pos += ws;
        let rest = &text[pos..];
        if rest.is_empty() {
            break;
        }
        if first_word(rest) == Some("solid") {
            continue;
        }
        // Other trailing text is ignored, as stl_io does, unless it holds facets that
        // would be lost without a word.
        if rest.windows(5).any(|w| w == b"facet") {
            return Err(StlErrorKind::Ascii {
                line: Some(line),
                reason: "facets after endsolid, outside any solid".to_owned(),
            });
        }
        break;
    }
    weld.finish(StlFormat::Ascii)
}

/// Length in bytes (through its `endsolid` line, or to the end) and line count of the
/// solid that `text` starts with.
fn solid_block(text: &[u8]) -> (usize, usize) {
    let mut pos = 0;
    let mut lines = 0;
    for l in text.split_inclusive(|&b| b == b'\n') {
        pos += l.len();
        lines += 1;
        if lines > 1 && first_word(l) == Some("endsolid") {
            break;
        }
    }
    (pos, lines)
}

/// The first word of the first line of `text`, split as stl_io splits (Unicode spaces).
fn first_word(text: &[u8]) -> Option<&str> {
    let line = text.split(|&b| b == b'\n').next()?;
    std::str::from_utf8(line).ok()?.split_whitespace().next()
}

/// Parses one `solid … endsolid` block with stl_io, whose first line is `first_line`.
fn parse_solid(block: &[u8], first_line: usize, weld: &mut Welder) -> Result<(), StlErrorKind> {
    // stl_io insists on "solid <name>" with a space; a bare "solid" (or "solid\tname",
    // or a name that is not UTF-8) gets a normalised first line. Line numbers are
    // unaffected. A first line stl_io cannot read would send it to its binary reader.
    let header_end = block
        .iter()
        .position(|&b| b == b'\n')
        .map_or(block.len(), |i| i + 1);
    let normalised;
    let plain = block.starts_with(b"solid ") && std::str::from_utf8(&block[..header_end]).is_ok();
    let input = if plain {
        block
    } else {
        normalised = [b"solid cleave\n", &block[header_end..]].concat();
        &normalised
    };
    let mut cursor = Cursor::new(input);
    let reader = stl_io::create_stl_reader(&mut cursor).map_err(|e| StlErrorKind::Ascii {
        line: Some(first_line),
        reason: e.to_string(),
    })?;
    let facets_before = weld.facets;
    for (k, t) in reader.enumerate() {
        match t {
            Ok(t) => weld.add(t.vertices.map(|v| v.0))?,
            Err(e) => return Err(locate_ascii_error(block, first_line, facets_before, k, &e)),
        }
    }
    Ok(())
}

/// What each of the seven lines of an ASCII facet must hold: first word, words, and
/// where its three numbers start.
const FACET_LINES: [(&str, usize, usize); 7] = [
    ("facet normal", 5, 2),
    ("outer loop", 2, 0),
    ("vertex", 4, 1),
    ("vertex", 4, 1),
    ("vertex", 4, 1),
    ("endloop", 1, 0),
    ("endfacet", 1, 0),
];

/// stl_io's errors carry no line, so find the bad line of facet `k` of the block
/// (the one stl_io failed on) by checking its seven lines the way stl_io reads them.
fn locate_ascii_error(
    block: &[u8],
    first_line: usize,
    facets_before: usize,
    k: usize,
    err: &io::Error,
) -> StlErrorKind {
    let facet = facets_before + k;
    let mut lines = block
        .split(|&b| b == b'\n')
        .enumerate()
        .skip(1)
        .map(|(i, l)| (first_line + i, l))
        .filter(|(_, l)| !l.iter().all(|b| b.is_ascii_whitespace()));
    // Skip the k facets stl_io read, remembering the last line for "ends early".
    let mut last_line = first_line;
    for (line_no, _) in lines.by_ref().take(7 * k) {
        last_line = line_no;
    }
    for (n, (expect, words, numbers)) in FACET_LINES.into_iter().enumerate() {
        let Some((line_no, raw)) = lines.next() else {
            let reason = if n == 0 {
                "the file ends without endsolid".to_owned()
            } else {
                format!("the file ends inside facet {}", facet + 1)
            };
            return StlErrorKind::Ascii {
                line: Some(last_line),
                reason,
            };
        };
        last_line = line_no;
        let bad = |reason: String| StlErrorKind::Ascii {
            line: Some(line_no),
            reason,
        };
        let Ok(text) = std::str::from_utf8(raw) else {
            return bad("the line is not UTF-8 text".to_owned());
        };
        let tokens: Vec<&str> = text.split_whitespace().collect();
        let keyword: Vec<&str> = expect.split(' ').collect();
        if tokens.len() != words || tokens[..keyword.len()] != keyword[..] {
            let shape = if numbers > 0 { " x y z" } else { "" };
            return bad(format!(
                "expected \"{expect}{shape}\", found \"{}\"",
                excerpt(text)
            ));
        }
        let coordinates = if numbers > 0 {
            &tokens[numbers..numbers + 3]
        } else {
            &[][..]
        };
        for tok in coordinates {
            match tok.parse::<f32>() {
                Err(_) => return bad(format!("\"{}\" is not a number", excerpt(tok))),
                Ok(x) if !x.is_finite() && expect == "vertex" => {
                    return StlErrorKind::NonFinite { facet };
                }
                Ok(x) if !x.is_finite() => {
                    return bad(format!("non-finite facet normal \"{}\"", excerpt(tok)));
                }
                Ok(_) => {}
            }
        }
    }
    StlErrorKind::Ascii {
        line: None,
        reason: err.to_string(),
    }
}

/// The start of a line for an error message, with control characters escaped.
fn excerpt(text: &str) -> String {
    let short: String = text.trim().chars().take(40).collect();
    let short = short.escape_debug().to_string();
    if text.trim().chars().count() > 40 {
        short + "…"
    } else {
        short
    }
}
