//! Byte and G-code parsing shared by the firmware flavours: framing for Klipper and RRF,
//! C's `strtol`/`strtod` as Marlin uses them, command words and parameters.

/// Klipper: the comment, a leading `N<n>` and a `*<checksum>` are stripped and ignored.
pub(super) fn frame_klipper(raw: &[u8]) -> String {
    let mut line = raw.trim_ascii();
    if let Some(semi) = line.iter().position(|&b| b == b';') {
        line = &line[..semi];
    }
    let line = skip_line_number(line.trim_ascii());
    let end = line.iter().position(|&b| b == b'*').unwrap_or(line.len());
    text(&line[..end])
}

/// RRF: a `*<checksum>` must match (else `None`: discarded without a reply); `N<n>` is
/// skipped without a sequence check.
pub(super) fn frame_rrf(raw: &[u8]) -> Option<String> {
    let mut line = raw.trim_ascii_start();
    if let Some(semi) = line.iter().position(|&b| b == b';') {
        line = &line[..semi];
    }
    if let Some(star) = line.iter().rposition(|&b| b == b'*') {
        if strtol(&line[star + 1..]) != i64::from(xor(&line[..star])) {
            return None;
        }
        line = &line[..star];
    }
    Some(text(skip_line_number(line)))
}

/// Lossy text, trimmed.
pub(super) fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes.trim_ascii()).into_owned()
}

pub(super) fn xor(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |acc, b| acc ^ b)
}

pub(super) fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// C's `strtol(s, NULL, 10)`: leading spaces, a sign, digits; 0 if there are none.
pub(super) fn strtol(bytes: &[u8]) -> i64 {
    let mut rest = bytes.trim_ascii_start();
    let negative = rest.first() == Some(&b'-');
    if matches!(rest.first(), Some(b'-' | b'+')) {
        rest = &rest[1..];
    }
    let mut value: i64 = 0;
    for &b in rest.iter().take_while(|b| b.is_ascii_digit()) {
        value = value.saturating_mul(10).saturating_add(i64::from(b - b'0'));
    }
    if negative { -value } else { value }
}

/// Skips a leading `N<digits>` and the spaces after it.
pub(super) fn skip_line_number(line: &[u8]) -> &[u8] {
    if line.first() != Some(&b'N') {
        return line;
    }
    let mut at = 1;
    if line.get(at) == Some(&b'-') {
        at += 1;
    }
    while line.get(at).is_some_and(u8::is_ascii_digit) {
        at += 1;
    }
    line[at..].trim_ascii_start()
}

/// The command word: an upper-case G, M or T with its number, leading zeros dropped
/// (`"G1"` for `"G01 X1"`, `"M862.3"`). `None` for anything else: the firmware does not
/// know such a line (lower case included, so a bit flip that turns `N` into `n` is
/// answered `Unknown command` instead of running the line unchecked as real Marlin would).
pub(super) fn command_word(cmd: &str) -> Option<String> {
    let bytes = cmd.as_bytes();
    let letter = *bytes.first()?;
    if !matches!(letter, b'G' | b'M' | b'T') {
        return None;
    }
    let len = bytes[1..]
        .iter()
        .take_while(|b| b.is_ascii_digit() || **b == b'.')
        .count();
    if len == 0 || !bytes[1].is_ascii_digit() {
        return None;
    }
    let number = &cmd[1..=len];
    let (whole, fraction) = number.split_once('.').unwrap_or((number, ""));
    let whole = whole.trim_start_matches('0');
    let whole = if whole.is_empty() { "0" } else { whole };
    let mut word = format!("{}{whole}", letter as char);
    if !fraction.is_empty() {
        word.push('.');
        word.push_str(fraction);
    }
    Some(word)
}

/// The parameters after the command word: each letter with the number-ish text after
/// it (`G1X10 Y-2.5` → X "10", Y "-2.5"). Lower-case letters count as upper case.
pub(super) fn params(cmd: &str) -> Vec<(u8, &str)> {
    let bytes = cmd.as_bytes();
    let mut at = 1 + bytes
        .iter()
        .skip(1)
        .take_while(|b| b.is_ascii_digit() || **b == b'.')
        .count();
    let mut out = Vec::new();
    while at < bytes.len() {
        let b = bytes[at];
        at += 1;
        if !b.is_ascii_alphabetic() {
            continue;
        }
        let start = at;
        while at < bytes.len() && !bytes[at].is_ascii_alphabetic() && bytes[at] != b' ' {
            at += 1;
        }
        out.push((b.to_ascii_uppercase(), &cmd[start..at]));
    }
    out
}

/// Marlin's `strtod`: the longest numeric prefix, 0 if none.
pub(super) fn lenient_f64(value: &str) -> f64 {
    let bytes = value.as_bytes();
    let mut end = 0;
    let mut seen_dot = false;
    while end < bytes.len() {
        let b = bytes[end];
        let ok = b.is_ascii_digit()
            || (end == 0 && (b == b'-' || b == b'+'))
            || (b == b'.' && !std::mem::replace(&mut seen_dot, true));
        if !ok {
            break;
        }
        end += 1;
    }
    value[..end].parse().unwrap_or(0.0)
}

pub(super) fn is_long(word: &str) -> bool {
    matches!(word, "G28" | "G29" | "G4" | "M109" | "M190" | "M400")
}
