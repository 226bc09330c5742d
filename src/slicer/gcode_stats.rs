//! Filament statistics of a sliced G-code file: what the slicer reports about itself, and what
//! its moves actually extrude, in total and per `;TYPE:` role (so support can be priced).
//!
//! Owns G-code reading for statistics; knows nothing of meshes or of printer protocols.

use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::path::{Path, PathBuf};

/// Used by the cm³ figures when the file does not say, because it is the common diameter.
const DEFAULT_FILAMENT_DIAMETER_MM: f64 = 1.75;

/// The roles PrusaSlicer gives to support extrusions; other slicers would need their own names.
const SUPPORT_ROLES: [&str; 2] = ["Support material", "Support material interface"];

/// What a G-code file says about itself and what its moves extrude.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct GcodeStats {
    /// Filament pushed by extruding moves, all roles (mm of filament).
    pub filament_mm: f64,
    /// Of which inside `;TYPE:Support material` and `;TYPE:Support material interface` sections (mm).
    pub support_mm: f64,
    /// Filament diameter from the slicer's config block (`; filament_diameter = 1.75`), if present.
    pub filament_diameter_mm: Option<f64>,
    /// The slicer's own `; filament used [mm] = ` figure, if present.
    pub reported_filament_mm: Option<f64>,
    /// `; filament used [cm3] = `, if present.
    pub reported_filament_cm3: Option<f64>,
    /// `; estimated printing time (normal mode) = 1d 2h 3m 4s` in seconds, if present.
    pub time_s: Option<f64>,
    /// Extruded filament per `;TYPE:` role, in order of first appearance (mm).
    pub by_role: Vec<(String, f64)>,
    /// The largest X, Y and Z an extruding move reaches (mm, the printer's
    /// coordinates): what a printer's build volume must hold. `None` without one.
    pub extent_mm: Option<[f64; 3]>,
    /// Lines read.
    pub lines: usize,
}

impl GcodeStats {
    /// The volume (cm³) of `length_mm` of filament of `diameter_mm`.
    pub fn cm3(length_mm: f64, diameter_mm: f64) -> f64 {
        let r = diameter_mm / 2.0;
        std::f64::consts::PI * r * r * length_mm / 1000.0
    }

    /// Total filament in cm³ (using filament_diameter_mm, default 1.75).
    pub fn filament_cm3(&self) -> f64 {
        Self::cm3(self.filament_mm, self.diameter_mm())
    }

    /// Support filament in cm³.
    pub fn support_cm3(&self) -> f64 {
        Self::cm3(self.support_mm, self.diameter_mm())
    }

    fn diameter_mm(&self) -> f64 {
        self.filament_diameter_mm
            .unwrap_or(DEFAULT_FILAMENT_DIAMETER_MM)
    }
}

/// Why a G-code file could not be read; `path` is `None` when reading from a plain reader.
#[derive(Debug, thiserror::Error)]
pub enum GcodeStatsError {
    /// Opening or reading failed.
    #[error("{}cannot read the G-code: {source}", at(.path))]
    Io {
        /// The file, if known.
        path: Option<PathBuf>,
        /// What the OS said.
        source: io::Error,
    },
    /// Nothing but blank lines, so most likely a failed or interrupted export.
    #[error("{}the file is empty, so there is no G-code to measure", at(.path))]
    Empty {
        /// The file, if known.
        path: Option<PathBuf>,
    },
    /// Text without a single G0/G1/G2/G3 move, such as an STL passed by mistake.
    #[error(
        "{}not G-code: {lines} lines without a single G0/G1/G2/G3 move \
         (was a mesh passed instead of the sliced file?)",
        at(.path)
    )]
    NotGcode {
        /// The file, if known.
        path: Option<PathBuf>,
        /// Lines read before giving up.
        lines: usize,
    },
}

fn at(path: &Option<PathBuf>) -> String {
    path.as_ref()
        .map(|p| format!("{}: ", p.display()))
        .unwrap_or_default()
}

/// Reads G-code text from any reader line by line (files can be hundreds of MB: stream, don't load whole).
pub fn gcode_stats(reader: impl BufRead) -> Result<GcodeStats, GcodeStatsError> {
    read_stats(reader, None)
}

/// Reads a G-code file.
pub fn gcode_stats_file(path: &Path) -> Result<GcodeStats, GcodeStatsError> {
    let file = File::open(path).map_err(|source| GcodeStatsError::Io {
        path: Some(path.to_path_buf()),
        source,
    })?;
    read_stats(BufReader::with_capacity(1 << 16, file), Some(path))
}

fn read_stats(
    mut reader: impl BufRead,
    path: Option<&Path>,
) -> Result<GcodeStats, GcodeStatsError> {
    let path = || path.map(Path::to_path_buf);
    let mut state = State::default();
    // One buffer for all lines: a slicer writes millions of them.
    let mut buf = Vec::new();
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|source| GcodeStatsError::Io {
                path: path(),
                source,
            })?;
        if n == 0 {
            break;
        }
        // Bytes, not `read_line`: a stray Latin-1 byte in a comment must not abort the read.
        state.line(&String::from_utf8_lossy(&buf));
    }
    if !state.any_text {
        return Err(GcodeStatsError::Empty { path: path() });
    }
    if !state.any_move {
        return Err(GcodeStatsError::NotGcode {
            path: path(),
            lines: state.stats.lines,
        });
    }
    Ok(state.stats)
}

/// The reader's machine state between lines.
#[derive(Default)]
struct State {
    stats: GcodeStats,
    /// Logical E position, as the firmware would have it.
    e: f64,
    relative_e: bool,
    /// Logical X, Y, Z position.
    at: [f64; 3],
    relative_xyz: bool,
    /// Index into `stats.by_role`; `None` before the first `;TYPE:` line.
    role: Option<usize>,
    in_support: bool,
    any_text: bool,
    any_move: bool,
}

impl State {
    fn line(&mut self, raw: &str) {
        self.stats.lines += 1;
        let line = raw.trim();
        if line.is_empty() {
            return;
        }
        self.any_text = true;
        if let Some(comment) = line.strip_prefix(';') {
            self.comment(comment.trim_start());
            return;
        }
        let code = line.split_once(';').map_or(line, |(code, _)| code);
        // Checksum framing `N12 G1 X5*71`: the checksum is not a word, and N is dropped below.
        let code = code.split_once('*').map_or(code, |(code, _)| code);
        self.command(code);
    }

    fn comment(&mut self, comment: &str) {
        if let Some(role) = comment.strip_prefix("TYPE:") {
            self.set_role(role.trim());
            return;
        }
        let Some((key, value)) = comment.split_once('=') else {
            return;
        };
        let value = value.trim();
        // Later lines win: the config block at the end of the file is the authoritative one.
        match key.trim() {
            "filament used [mm]" => self.stats.reported_filament_mm = sum_list(value),
            "filament used [cm3]" => self.stats.reported_filament_cm3 = sum_list(value),
            "estimated printing time (normal mode)" => self.stats.time_s = parse_time_s(value),
            // Multi-extruder configs list one per extruder; the first is the one moves use.
            "filament_diameter" => {
                self.stats.filament_diameter_mm = value
                    .split(',')
                    .next()
                    .and_then(|d| d.trim().parse::<f64>().ok())
                    .filter(|d| d.is_finite() && *d > 0.0);
            }
            _ => {}
        }
    }

    fn set_role(&mut self, name: &str) -> usize {
        let by_role = &mut self.stats.by_role;
        let index = by_role
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| {
                by_role.push((name.to_string(), 0.0));
                by_role.len() - 1
            });
        self.role = Some(index);
        self.in_support = SUPPORT_ROLES.contains(&name);
        index
    }

    fn command(&mut self, code: &str) {
        let mut words = Words { rest: code }.peekable();
        if words.peek().is_some_and(|w| w.letter == b'N') {
            words.next();
        }
        let Some(Word {
            letter,
            value: Some(number),
        }) = words.next()
        else {
            return;
        };
        match (letter, number) {
            (b'G', 0.0..=3.0) if number.fract() == 0.0 => {
                self.any_move = true;
                self.mov(number == 2.0 || number == 3.0, words);
            }
            (b'G', 90.0) => (self.relative_e, self.relative_xyz) = (false, false),
            (b'G', 91.0) => (self.relative_e, self.relative_xyz) = (true, true),
            (b'M', 82.0) => self.relative_e = false,
            (b'M', 83.0) => self.relative_e = true,
            (b'G', 92.0) => self.set_position(words),
            _ => {}
        }
    }

    fn mov(&mut self, arc: bool, words: impl Iterator<Item = Word>) {
        let mut travels = false;
        let mut e = None;
        let from = self.at;
        for word in words {
            if let (Some(axis), Some(v)) = (axis(word.letter), word.value) {
                self.at[axis] = if self.relative_xyz {
                    self.at[axis] + v
                } else {
                    v
                };
            }
            match word.letter {
                b'X' | b'Y' => travels = true,
                b'I' | b'J' if arc => travels = true,
                // A malformed E is skipped like any other bad word: the move then pushes nothing.
                b'E' => e = word.value.or(e),
                _ => {}
            }
        }
        let Some(e) = e else { return };
        let delta = if self.relative_e { e } else { e - self.e };
        self.e = if self.relative_e { self.e + e } else { e };
        // E-only moves are (un)retractions and negative XY moves are wipes: neither is material
        // left in the part, and leaving them out is what matches the slicer's own total.
        if travels && delta > 0.0 {
            self.extrude(delta);
            // Both ends: the material is laid along the whole segment.
            let extent = self.stats.extent_mm.get_or_insert(from);
            for i in 0..3 {
                extent[i] = extent[i].max(from[i]).max(self.at[i]);
            }
        }
    }

    fn extrude(&mut self, mm: f64) {
        self.stats.filament_mm += mm;
        if self.in_support {
            self.stats.support_mm += mm;
        }
        let index = match self.role {
            Some(i) => i,
            // Extrusion before any `;TYPE:` (hand-written or other slicers) gets an unnamed role,
            // so that `by_role` still adds up to `filament_mm`.
            None => self.set_role(""),
        };
        self.stats.by_role[index].1 += mm;
    }

    fn set_position(&mut self, words: impl Iterator<Item = Word>) {
        let mut any = false;
        for word in words {
            any = true;
            match (word.letter, word.value) {
                (b'E', Some(e)) => self.e = e,
                (letter, Some(v)) => {
                    if let Some(axis) = axis(letter) {
                        self.at[axis] = v;
                    }
                }
                _ => {}
            }
        }
        // A bare G92 zeroes every axis; with arguments only the named axes change.
        if !any {
            self.e = 0.0;
            self.at = [0.0; 3];
        }
    }
}

/// The position index of an axis letter.
fn axis(letter: u8) -> Option<usize> {
    match letter {
        b'X' => Some(0),
        b'Y' => Some(1),
        b'Z' => Some(2),
        _ => None,
    }
}

/// One G-code word: a letter and its number, `None` if the number did not parse.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Word {
    letter: u8,
    value: Option<f64>,
}

/// The words of a comment-free line, spaced (`G1 X1 E2`) or run together (`G1X1E2`).
struct Words<'a> {
    rest: &'a str,
}

impl Iterator for Words<'_> {
    type Item = Word;

    fn next(&mut self) -> Option<Word> {
        loop {
            let bytes = self.rest.as_bytes();
            let &first = bytes.first()?;
            if first.is_ascii_alphabetic() {
                // Numbers have no exponent in G-code, so `E` always starts the next word.
                let len = bytes[1..]
                    .iter()
                    .take_while(|b| b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'+'))
                    .count();
                let number = &self.rest[1..1 + len];
                self.rest = &self.rest[1 + len..];
                let value = number.parse::<f64>().ok().filter(|v| v.is_finite());
                return Some(Word {
                    letter: first.to_ascii_uppercase(),
                    value,
                });
            }
            // RepRap-style `(comment)`s; an unclosed one runs to the end of the line.
            let skip = if first == b'(' {
                bytes
                    .iter()
                    .position(|&b| b == b')')
                    .map_or(bytes.len(), |i| i + 1)
            } else {
                // Spaces and stray bytes; a whole UTF-8 character so the slicing stays valid.
                self.rest.chars().next().map_or(1, char::len_utf8)
            };
            self.rest = &self.rest[skip..];
        }
    }
}

/// `"123.4"` or, for several extruders, `"100.0, 23.4"`: the sum, `None` if any part is bad.
fn sum_list(value: &str) -> Option<f64> {
    value
        .split(',')
        .map(|v| v.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .sum()
}

/// PrusaSlicer's `1d 2h 3m 4s` (leading units omitted when zero) in seconds.
fn parse_time_s(text: &str) -> Option<f64> {
    let mut total = 0.0;
    let mut any = false;
    for part in text.split_whitespace() {
        let unit = part
            .len()
            .checked_sub(1)
            .filter(|&i| part.is_char_boundary(i))?;
        let scale = match &part[unit..] {
            "d" => 86_400.0,
            "h" => 3_600.0,
            "m" => 60.0,
            "s" => 1.0,
            _ => return None,
        };
        let n: f64 = part[..unit]
            .parse()
            .ok()
            .filter(|n: &f64| n.is_finite() && *n >= 0.0)?;
        total += n * scale;
        any = true;
    }
    any.then_some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(text: &str) -> GcodeStats {
        gcode_stats(text.as_bytes()).unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn absolute_e_counts_deltas() {
        let s = stats("G1 X1 E1\nG1 X2 E3.5\nG1 X3 E3.5\n");
        assert!(close(s.filament_mm, 3.5));
        assert_eq!(s.lines, 3);
    }

    #[test]
    fn relative_e_after_m83() {
        let s = stats("M83\nG1 X1 E1\nG1 X2 E0.5\nM82\nG1 X3 E2\n");
        // After M83 the position is 1.5, so the absolute E2 pushes 0.5 more.
        assert!(close(s.filament_mm, 2.0));
    }

    #[test]
    fn g91_is_relative_and_g90_absolute_for_e() {
        let s = stats("G91\nG1 X1 E1\nG1 X1 E1\nG90\nG1 X5 E3\n");
        assert!(close(s.filament_mm, 3.0));
        // M83 before G90: Marlin's G90 makes E absolute again.
        let s = stats("M83\nG90\nG1 X1 E1\nG1 X2 E1\n");
        assert!(close(s.filament_mm, 1.0));
    }

    #[test]
    fn the_extent_is_where_material_goes_not_where_the_head_travels() {
        // A travel to the far corner, a purge at y = -3, a layer at z = 0.2..12.
        let s = stats(
            "G28\nG1 X240 Y200 Z30 F9000\nG1 Z0.2\nG1 X10 Y-3 E0\nG1 X60 Y-3 E5\n\
             G1 X80 Y90 E6\nG1 Z12\nG1 X120 Y95 E7\nG1 X200 Y200 Z40\n",
        );
        assert_eq!(s.extent_mm, Some([120.0, 95.0, 12.0]));
        // Relative moves add up; G92 sets the logical position.
        let s = stats("G92 X100 Y100 Z5\nG91\nG1 X10 Y-20 E1\nG1 Z1\nG1 X5 E1\n");
        assert_eq!(s.extent_mm, Some([115.0, 100.0, 6.0]));
        assert_eq!(stats("G1 X1\n").extent_mm, None);
    }

    #[test]
    fn g92_sets_and_resets_e() {
        let s = stats("G1 X1 E5\nG92 E0\nG1 X2 E1\nG92 E10\nG1 X3 E11\n");
        assert!(close(s.filament_mm, 7.0));
        // G92 with other axes keeps E; a bare G92 zeroes it.
        let s = stats("G1 X1 E5\nG92 X0 Y0\nG1 X2 E6\nG92\nG1 X3 E1\n");
        assert!(close(s.filament_mm, 7.0));
    }

    #[test]
    fn retractions_and_wipes_are_not_extrusion() {
        let s = stats(
            "G92 E0\nG1 X1 E1\nG1 E0.2 F2400\nG1 E1 F2400\n\
             G1 X2 E2\n;WIPE_START\nG1 X3 E1.6\n;WIPE_END\nG1 E2\nG1 Z5 E3\nG1 X4 E4\n",
        );
        // 1 + 1 around the retraction, then E 2 → 4 with a Z-only 1 skipped in between: 1 more.
        assert!(close(s.filament_mm, 3.0));
    }

    #[test]
    fn arcs_extrude_with_ij_only() {
        let s = stats("G2 I5 J0 E2\nG3 X1 Y1 I1 J1 E3\nG1 I5 E4\n");
        assert!(close(s.filament_mm, 3.0));
    }

    #[test]
    fn roles_switch_and_support_is_summed() {
        let s = stats(
            "G1 X0 E0.5\n;TYPE:Perimeter\nG1 X1 E1.5\n;TYPE:Support material\nG1 X2 E3.5\n\
             ;TYPE:Perimeter\nG1 X3 E4\n;TYPE:Support material interface\nG1 X4 E5\n\
             ;TYPE:Custom\nG1 E6\n",
        );
        assert!(close(s.filament_mm, 5.0));
        assert!(close(s.support_mm, 3.0));
        let roles: Vec<(&str, f64)> = s.by_role.iter().map(|(n, v)| (n.as_str(), *v)).collect();
        assert_eq!(
            roles,
            [
                ("", 0.5),
                ("Perimeter", 1.5),
                ("Support material", 2.0),
                ("Support material interface", 1.0),
                ("Custom", 0.0),
            ]
        );
    }

    #[test]
    fn framing_case_spacing_and_junk_are_tolerated() {
        let s = stats(
            "N1 G92 E0*67\r\n  n2 g1 x1 e1 ; lower case\r\nN3 G1X2Y1E2.5*12\r\n\
             G1 X3 Eabc\nG1 X4 E1.2.3\nG1 (move) X5 E3\nG1 X6 E\u{fffd}4\n",
        );
        // 1 + 1.5, then the three malformed E words push nothing and the last good move 0.5.
        assert!(close(s.filament_mm, 3.0));
        assert_eq!(s.lines, 7);
    }

    #[test]
    fn non_utf8_bytes_do_not_panic() {
        let mut bytes = b"; caf\xe9\nG1 X1 E1 ; \xff\xfe\n;TYPE:\xc3(\n".to_vec();
        bytes.extend_from_slice(b"G1 X\xff2 E2\n");
        let s = gcode_stats(bytes.as_slice()).unwrap();
        assert!(close(s.filament_mm, 2.0));
    }

    #[test]
    fn slicer_summary_and_config_are_read() {
        let s = stats(
            "G1 X1 E1\n; filament used [mm] = 6539.20\n; filament used [cm3] = 15.73\n\
             ; estimated printing time (normal mode) = 1h 13m 20s\n; filament_diameter = 2.85,1.75\n",
        );
        assert_eq!(s.reported_filament_mm, Some(6539.2));
        assert_eq!(s.reported_filament_cm3, Some(15.73));
        assert_eq!(s.time_s, Some(4400.0));
        assert_eq!(s.filament_diameter_mm, Some(2.85));
        assert!(close(s.filament_cm3(), GcodeStats::cm3(1.0, 2.85)));
        assert!(close(
            stats("G1 X1 E1000\n").filament_cm3(),
            2.405_281_875_404_685
        ));
    }

    #[test]
    fn time_strings_parse() {
        assert_eq!(parse_time_s("1d 2h 3m 4s"), Some(93_784.0));
        assert_eq!(parse_time_s("44m 21s"), Some(2_661.0));
        assert_eq!(parse_time_s("12s"), Some(12.0));
        assert_eq!(parse_time_s(""), None);
        assert_eq!(parse_time_s("12"), None);
        assert_eq!(parse_time_s("3x 4s"), None);
        assert_eq!(parse_time_s("é"), None);
    }

    #[test]
    fn empty_and_non_gcode_are_errors() {
        for text in ["", "\n\r\n  \n"] {
            let err = gcode_stats(text.as_bytes()).unwrap_err();
            assert!(
                matches!(err, GcodeStatsError::Empty { path: None }),
                "{err}"
            );
        }
        let stl = "solid cube\n  facet normal 0 0 1\n    outer loop\n      vertex 0 0 1\n\
                   endloop\n  endfacet\nendsolid cube\n";
        let err = gcode_stats(stl.as_bytes()).unwrap_err();
        assert!(
            matches!(err, GcodeStatsError::NotGcode { lines: 7, .. }),
            "{err}"
        );
        assert!(err.to_string().starts_with("not G-code"), "{err}");
        // Comments and setup but no move is still not something to measure.
        assert!(gcode_stats("; hi\nM104 S200\nG28\n".as_bytes()).is_err());
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.gcode");
        let err = gcode_stats_file(&missing).unwrap_err();
        assert!(matches!(err, GcodeStatsError::Io { path: Some(_), .. }));
        assert!(err.to_string().contains("missing.gcode"), "{err}");
        let empty = dir.path().join("empty.gcode");
        std::fs::write(&empty, "").unwrap();
        let err = gcode_stats_file(&empty).unwrap_err();
        assert!(
            err.to_string().contains("empty.gcode: the file is empty"),
            "{err}"
        );
    }
}
