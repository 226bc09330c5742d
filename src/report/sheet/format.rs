//! Numbers and text as the sheet shows them: escaped, grouped, never "-0.0".

/// What the sheet shows for a value the record does not have.
pub(super) const DASH: &str = "—";

/// Escapes text for HTML content and quoted attributes.
pub(super) fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// A whole number with thousands grouped.
pub(super) fn int(n: impl std::fmt::Display) -> String {
    group(&n.to_string())
}

/// A number with `decimals` decimals, or "—".
pub(super) fn num(v: Option<f64>, decimals: usize) -> String {
    v.map_or(DASH.into(), |x| fixed(x, decimals))
}

/// Fixed decimals with thousands grouped; never "-0.0".
pub(super) fn fixed(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    let s = if s.starts_with('-') && !s.bytes().any(|b| b.is_ascii_digit() && b != b'0') {
        s[1..].to_string()
    } else {
        s
    };
    group(&s)
}

/// Two decimals below 10, one above: small volumes keep their precision.
pub(super) fn short(x: f64) -> String {
    fixed(x, if x.abs() < 10.0 { 2 } else { 1 })
}

/// One decimal, dropped when it is zero ("6" mm, "6.5" mm).
pub(super) fn trimmed(x: f64) -> String {
    let s = fixed(x, 1);
    match s.strip_suffix(".0") {
        Some(whole) => whole.to_string(),
        None => s,
    }
}

/// Inserts a comma every three digits of the integer part of a formatted number.
fn group(s: &str) -> String {
    let (sign, rest) = s.strip_prefix('-').map_or(("", s), |r| ("-", r));
    let (whole, frac) = rest
        .split_once('.')
        .map_or((rest, None), |(w, f)| (w, Some(f)));
    if !whole.bytes().all(|b| b.is_ascii_digit()) {
        return s.to_string();
    }
    let mut out = String::from(sign);
    for (i, c) in whole.chars().enumerate() {
        if i > 0 && (whole.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    if let Some(f) = frac {
        out.push('.');
        out.push_str(f);
    }
    out
}

/// A file name, escaped, that may wrap after `/`, `_` and `-` (long names in a narrow column).
pub(super) fn file_name(name: &str) -> String {
    let escaped = escape(name);
    // None of these characters occurs inside an entity, so the escaping stays intact.
    let mut out = String::with_capacity(escaped.len() + 16);
    for c in escaped.chars() {
        out.push(c);
        if matches!(c, '/' | '_' | '-') {
            out.push_str("<wbr>");
        }
    }
    out
}

/// A small colour square, or nothing if `colour` is not a plain hex colour.
pub(super) fn swatch(colour: Option<&str>) -> String {
    match colour.filter(|c| is_hex_colour(c)) {
        Some(c) => format!("<span class=\"swatch\" style=\"background:{c}\"></span>"),
        None => String::new(),
    }
}

/// `#rgb`, `#rgba`, `#rrggbb` or `#rrggbbaa`: anything else could smuggle CSS (and a
/// fetch) into a style attribute.
fn is_hex_colour(c: &str) -> bool {
    c.strip_prefix('#').is_some_and(|h| {
        matches!(h.len(), 3 | 4 | 6 | 8) && h.bytes().all(|b| b.is_ascii_hexdigit())
    })
}

/// A picture path as an escaped `src`, or `None` if it is not relative (a URL or an
/// absolute path would break the folder's portability or fetch from the network).
pub(super) fn relative_src(path: &str) -> Option<String> {
    let before_slash = path.split(['/', '\\']).next().unwrap_or("");
    if path.is_empty() || path.starts_with(['/', '\\']) || before_slash.contains(':') {
        return None;
    }
    // Characters that a URL would read as query, fragment or escape.
    let mut url = String::with_capacity(path.len());
    for c in path.chars() {
        match c {
            '%' => url.push_str("%25"),
            '#' => url.push_str("%23"),
            '?' => url.push_str("%3F"),
            ' ' => url.push_str("%20"),
            '\\' => url.push('/'),
            _ => url.push(c),
        }
    }
    Some(escape(&url))
}

/// A print time as people read it: `2 h 05 min`, `12 min 05 s`.
pub fn duration_text(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    let (h, m, sec) = (s / 3600, s / 60 % 60, s % 60);
    if h > 0 {
        format!("{h} h {m:02} min")
    } else {
        format!("{m} min {sec:02} s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_formatted_for_people() {
        assert_eq!(fixed(1234567.891, 1), "1,234,567.9");
        assert_eq!(fixed(-0.04, 1), "0.0");
        assert_eq!(fixed(-1234.0, 0), "-1,234");
        assert_eq!(trimmed(6.0), "6");
        assert_eq!(short(0.456), "0.46");
        assert_eq!(int(12000), "12,000");
        assert_eq!(num(None, 1), DASH);
        assert_eq!(duration_text(725.0), "12 min 05 s");
        assert_eq!(duration_text(7300.0), "2 h 01 min");
    }

    #[test]
    fn only_plain_hex_colours_make_a_swatch() {
        assert!(swatch(Some("#4e79a7")).contains("background:#4e79a7"));
        assert_eq!(swatch(Some("red;background:url(http://x/y.png)")), "");
        assert_eq!(swatch(None), "");
    }
}
