//! `assembly.html`: the sheet a user reads at the printer, a bag of printed parts in hand.
//!
//! It is rendered from the `assembly.json` record alone, so the two can never disagree, and
//! it reads every key defensively: a missing or odd value shows as "—", never a panic.
//! The page is self-contained (inline CSS and SVG, no scripts, fonts or fetches) and
//! prints on A4.

use std::fmt::Write;

use serde_json::Value;

/// What the sheet shows for a value the record lacks or holds in an unexpected form.
const DASH: &str = "—";

/// Side of every picture the record refers to, in pixels.
const PICTURE_PX: u32 = 800;

/// Appends formatted text to a `String`; writing to a `String` cannot fail.
macro_rules! put {
    ($out:expr, $($arg:tt)*) => {
        let _ = write!($out, $($arg)*);
    };
}

mod slicing;

pub use slicing::duration_text;

/// The assembly sheet: a self-contained HTML page rendered only from the assembly.json record.
pub fn assembly_html(record: &Value) -> String {
    let source = record
        .pointer("/source/file")
        .map(text)
        .unwrap_or_else(|| DASH.to_string());
    let mut out = String::new();
    put!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>Assembly sheet — {source}</title>\n<style>{CSS}</style>\n</head>\n<body>\n\
         <header><h1>Assembly sheet</h1><p class=\"subtitle\">{source}</p></header>\n"
    );
    out.push_str(&summary(record));
    out.push_str(&pictures(record));
    out.push_str(&pieces_table(record));
    out.push_str(&piece_cards(record));
    out.push_str(&steps(record));
    out.push_str(&slicing::slicing(record));
    out.push_str(&pareto(record));
    out.push_str(&footer(record));
    out.push_str("</body>\n</html>\n");
    out
}

const CSS: &str = r#"
@page { size: A4; margin: 12mm }
* { box-sizing: border-box; -webkit-print-color-adjust: exact; print-color-adjust: exact }
html { color-scheme: light }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif;
  font-size: 11pt; line-height: 1.4; color: #222; background: #fff; max-width: 190mm; margin: 0 auto; padding: 1em }
header h1 { font-size: 1.7em; margin: 0 }
.subtitle { margin: 0 0 1em; color: #555; font-size: 1.1em; overflow-wrap: anywhere }
h2 { font-size: 1.25em; margin: 1.6em 0 .5em; padding-bottom: .2em; border-bottom: 1px solid #ddd; break-after: avoid }
section > p { margin: .3em 0 .8em }
.facts { display: grid; grid-template-columns: max-content 1fr; gap: .25em 1.2em; margin: 0 }
.facts dt { color: #555 }
.facts dd { margin: 0; font-weight: 600; overflow-wrap: anywhere }
.warning { border: 2px solid #c0392b; background: #fdecea; color: #7b1f16; padding: .6em .8em; border-radius: 4px; margin: 1em 0; break-inside: avoid }
figure { margin: 0 0 1em; break-inside: avoid }
figcaption { font-size: .9em; color: #555; margin-top: .3em }
img { display: block; max-width: 100%; height: auto; border: 1px solid #e3e3e3; background: #fafafa }
.missing { display: flex; align-items: center; justify-content: center; aspect-ratio: 1; border: 1px dashed #bbb; color: #888 }
table { width: 100%; border-collapse: collapse; font-size: .88em }
th, td { text-align: left; vertical-align: top; padding: .35em .45em; border-bottom: 1px solid #e3e3e3 }
thead th { background: #f3f4f6; border-bottom: 1px solid #ccc }
tr { break-inside: avoid }
.num { text-align: right; font-variant-numeric: tabular-nums }
td.num { white-space: nowrap }
.note { font-size: .85em; color: #555 }
.swatch { display: inline-block; width: .9em; height: .9em; margin-right: .35em; vertical-align: -.1em; border-radius: 2px; border: 1px solid rgba(0,0,0,.35) }
.cards { display: grid; grid-template-columns: repeat(2, minmax(0, 1fr)); gap: 1em }
.card figcaption { color: #222 }
.card .file { color: #555 }
ol.steps { padding-left: 1.6em }
ol.steps li { margin: .35em 0; break-inside: avoid }
.chart svg { display: block; width: 100%; height: auto; break-inside: avoid }
footer { margin-top: 2em; padding-top: .5em; border-top: 1px solid #ddd; font-size: .8em; color: #666 }
footer dl { display: flex; flex-wrap: wrap; gap: .2em 1.4em; margin: .3em 0 0 }
footer dt { display: inline }
footer dd { display: inline; margin: 0 0 0 .3em; color: #333 }
@media print { body { max-width: none; padding: 0 } }
"#;

// ---------------------------------------------------------------------------------------
// Sections

/// (1) The facts a user checks first, and a warning if not every piece is printable.
fn summary(r: &Value) -> String {
    let before = r
        .pointer("/source/overhang_mm2/best_pose")
        .and_then(Value::as_f64);
    let after = r.get("overhang_mm2").and_then(Value::as_f64);
    let mm2 = |x: Option<f64>| x.map_or(DASH.to_string(), |x| format!("{} mm²", fixed(x, 1)));
    let reduction = r
        .get("reduction")
        .and_then(Value::as_f64)
        .map_or(DASH.to_string(), |x| format!("{}%", fixed(x * 100.0, 1)));
    let feasible = r.get("feasible").and_then(Value::as_bool);
    let rows = [
        (
            "Source file",
            r.pointer("/source/file").map_or(DASH.into(), text),
        ),
        ("Pieces", count(r.get("pieces"))),
        ("Overhang", format!("{} → {}", mm2(before), mm2(after))),
        ("Reduction", reduction),
        ("Method", r.get("method").map_or(DASH.into(), text)),
        ("Seed", int(r.get("seed"))),
        ("Evaluations", int(r.get("evaluations"))),
        (
            "Time",
            r.get("wall_s")
                .and_then(Value::as_f64)
                .map_or(DASH.into(), |s| format!("{} s", fixed(s, 1))),
        ),
        (
            "All pieces printable",
            match feasible {
                Some(true) => "yes".into(),
                Some(false) => "no".into(),
                None => DASH.into(),
            },
        ),
    ];
    let mut out = String::from("<section id=\"summary\">\n<h2>Summary</h2>\n");
    if feasible == Some(false) {
        out.push_str(
            "<div class=\"warning\" role=\"alert\"><strong>Warning: not every piece is printable \
             as planned.</strong> At least one piece is smaller than the minimum piece size, does \
             not fit the build volume, or has no stable print pose. Check the pieces below before \
             printing.</div>\n",
        );
    }
    out.push_str("<dl class=\"facts\">\n");
    for (k, v) in rows {
        put!(out, "<dt>{k}</dt><dd>{v}</dd>\n");
    }
    out.push_str("</dl>\n</section>\n");
    out
}

/// (2) The whole model and the exploded view, large.
fn pictures(r: &Value) -> String {
    let mut out = String::from("<section id=\"pictures\">\n<h2>Pictures</h2>\n");
    out.push_str(&figure(
        r.pointer("/pictures/model"),
        "The whole model with its pieces in colour and numbered",
        "The whole model. Each piece has its own colour and number, matching the table below.",
        "",
    ));
    out.push_str(&figure(
        r.pointer("/pictures/exploded"),
        "Exploded view of the pieces with the cut planes",
        "Exploded view: the pieces pulled apart along their cuts, with the cut planes shown.",
        "",
    ));
    out.push_str("</section>\n");
    out
}

/// (3) One row per piece: what it is, how big, how to print it, what it joins.
fn pieces_table(r: &Value) -> String {
    let mut out = String::from(
        "<section id=\"pieces\">\n<h2>Pieces</h2>\n<table>\n<thead><tr><th>Piece</th><th>File</th>\
         <th class=\"num\">Size (mm)</th><th class=\"num\">Volume (cm³)</th>\
         <th class=\"num\">Overhang (mm²)</th><th>Print orientation</th><th>Mates</th>\
         <th>Label</th></tr></thead>\n<tbody>\n",
    );
    let pieces = array(r.get("pieces"));
    if pieces.is_empty() {
        put!(out, "<tr><td colspan=\"8\">{DASH}</td></tr>\n");
    }
    for p in pieces {
        let size = p
            .get("size_mm")
            .and_then(numbers3)
            .map_or(DASH.into(), |[x, y, z]| {
                format!("{} × {} × {}", fixed(x, 1), fixed(y, 1), fixed(z, 1))
            });
        let volume = p
            .get("volume_mm3")
            .and_then(Value::as_f64)
            .map_or(DASH.into(), |v| short(v / 1000.0));
        put!(
            out,
            "<tr><td class=\"num\">{}{}</td><td class=\"file\">{}</td><td class=\"num\">{size}</td>\
             <td class=\"num\">{volume}</td><td class=\"num\">{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            swatch(p.get("colour")),
            int(p.get("id")),
            file_name(p.get("file")),
            num(p.get("overhang_mm2"), 1),
            orientation(p),
            mates(p.get("mates")),
            label(p),
        );
    }
    out.push_str(
        "</tbody>\n</table>\n<p class=\"note\">Tilt: the angle between the model’s up and the \
         piece’s up as it prints.</p>\n</section>\n",
    );
    out
}

/// (4) Each piece in its print pose, so a printed part can be matched to its number.
fn piece_cards(r: &Value) -> String {
    let mut out = String::from(
        "<section id=\"cards\">\n<h2>Each piece as printed</h2>\n<p>Each piece in the pose it \
         prints in; red marks the overhang that remains.</p>\n<div class=\"cards\">\n",
    );
    let pieces = array(r.get("pieces"));
    if pieces.is_empty() {
        put!(out, "<p>{DASH}</p>\n");
    }
    for p in pieces {
        let id = int(p.get("id"));
        let caption = format!(
            "{}<strong>Piece {id}</strong> · <span class=\"file\">{}</span> · overhang {} mm²",
            swatch(p.get("colour")),
            file_name(p.get("file")),
            num(p.get("overhang_mm2"), 1),
        );
        let alt = format!("Piece {id} in its print pose; red marks remaining overhang");
        out.push_str(&figure(p.get("picture"), &alt, &caption, "card"));
    }
    out.push_str("</div>\n</section>\n");
    out
}

/// (5) The assembly order, one join per step (plus any extra cuts the piece closes).
fn steps(r: &Value) -> String {
    let mut out = String::from("<section id=\"steps\">\n<h2>Assembly</h2>\n");
    let steps = array(r.get("steps"));
    if steps.is_empty() {
        put!(out, "<p>{DASH}</p>\n</section>\n");
        return out;
    }
    let colours = array(r.get("pieces"));
    let colour_of = |piece: Option<&Value>| {
        let id = piece.and_then(Value::as_u64)?;
        colours
            .iter()
            .find(|p| p.get("id").and_then(Value::as_u64) == Some(id))?
            .get("colour")
    };
    out.push_str("<ol class=\"steps\">\n");
    for s in steps {
        let piece = s.get("piece");
        let who = format!("{}piece {}", swatch(colour_of(piece)), int(piece));
        let joins = array(s.get("joins"));
        let body = match joins.split_first() {
            None => format!("Start with {who}."),
            Some((first, rest)) => {
                let along = |j: &Value| {
                    format!(
                        "piece {} along cut {}",
                        int(j.get("piece")),
                        int(j.get("cut"))
                    )
                };
                let mut t = format!("Join {who} to {}", along(first));
                if !rest.is_empty() {
                    let more: Vec<String> =
                        rest.iter().map(|j| format!("to {}", along(j))).collect();
                    put!(t, " (and {})", more.join(", and "));
                }
                t + "."
            }
        };
        // The record's own number wins, so the sheet and the JSON name the same step.
        let value = s
            .get("step")
            .and_then(Value::as_u64)
            .map_or(String::new(), |n| format!(" value=\"{n}\""));
        put!(out, "<li class=\"step\"{value}>{body}</li>\n");
    }
    out.push_str("</ol>\n</section>\n");
    out
}

/// (6) The trade-off the search found, with the decomposition on this sheet marked.
fn pareto(r: &Value) -> String {
    let mut out = String::from("<section id=\"pareto\">\n<h2>Cuts versus overhang</h2>\n");
    let points: Vec<Point> = array(r.get("pareto"))
        .iter()
        .filter_map(Point::from_record)
        .collect();
    if points.is_empty() {
        put!(out, "<p>{DASH}</p>\n</section>\n");
        return out;
    }
    put!(
        out,
        "<figure class=\"chart\">\n{}<figcaption>Each dot is one decomposition the search kept: more \
         cuts leave less overhang to print but give more pieces to glue. Hollow grey dots break a \
         limit (piece too small, too big for the printer, or without a pose). The ringed dot is the \
         decomposition on this sheet.</figcaption>\n</figure>\n</section>\n",
        pareto_svg(&points)
    );
    out
}

/// (7) The settings the run used, so it can be repeated.
fn footer(r: &Value) -> String {
    let mut out = String::from("<footer>\n<strong>Settings</strong>\n");
    match r.get("settings").and_then(Value::as_object) {
        Some(settings) if !settings.is_empty() => {
            out.push_str("<dl>\n");
            for (k, v) in settings {
                put!(
                    out,
                    "<div><dt>{}:</dt><dd>{}</dd></div>\n",
                    escape(k),
                    setting(v)
                );
            }
            out.push_str("</dl>\n");
        }
        _ => {
            put!(out, " {DASH}\n");
        }
    }
    out.push_str("</footer>\n");
    out
}

// ---------------------------------------------------------------------------------------
// Pieces of sections

/// A figure with the picture at `path`, or a placeholder if the record has no usable path.
fn figure(path: Option<&Value>, alt: &str, caption_html: &str, class: &str) -> String {
    let class = if class.is_empty() {
        String::new()
    } else {
        format!(" class=\"{class}\"")
    };
    let picture = match path.and_then(Value::as_str).and_then(relative_src) {
        Some(src) => format!(
            "<img src=\"{src}\" alt=\"{}\" width=\"{PICTURE_PX}\" height=\"{PICTURE_PX}\">",
            escape(alt)
        ),
        None => format!("<div class=\"missing\">{DASH}</div>"),
    };
    format!("<figure{class}>{picture}<figcaption>{caption_html}</figcaption></figure>\n")
}

/// How a piece goes on the bed: its tilt from the model's up and the face it rests on.
fn orientation(p: &Value) -> String {
    let tilt = p
        .get("tilt_deg")
        .and_then(Value::as_f64)
        .map_or(DASH.into(), |t| format!("{}°", fixed(t, 1)));
    let rests = match p.get("rests_on") {
        Some(Value::String(s)) if s == "surface" => "model surface".to_string(),
        Some(Value::Object(o)) if o.contains_key("cut") => {
            format!("cut {} face", int(o.get("cut")))
        }
        _ => DASH.to_string(),
    };
    format!("tilt {tilt}, rests on {rests}")
}

/// "piece 2 across cut 1, …", "none" for a piece with no mates.
fn mates(m: Option<&Value>) -> String {
    let Some(Value::Array(mates)) = m else {
        return DASH.into();
    };
    if mates.is_empty() {
        return "none".into();
    }
    let parts: Vec<String> = mates
        .iter()
        .map(|m| {
            format!(
                "piece {} across cut {}",
                int(m.get("piece")),
                int(m.get("cut"))
            )
        })
        .collect();
    parts.join(", ")
}

/// The engraved number, or the record's note on why there is none.
fn label(p: &Value) -> String {
    let engraved = p.get("label").filter(|l| l.is_object()).map(|l| {
        let height = l
            .get("height_mm")
            .and_then(Value::as_f64)
            .map_or(String::new(), |h| format!(", {} mm high", trimmed(h)));
        format!(
            "engraved ‘{}’ on cut {} face{height}",
            l.get("text").map_or(DASH.into(), text),
            int(l.get("cut"))
        )
    });
    let note = p.get("label_note").and_then(Value::as_str).map(escape);
    match (engraved, note) {
        (Some(e), Some(n)) => format!("{e} ({n})"),
        (Some(e), None) => e,
        (None, Some(n)) => n,
        (None, None) => DASH.into(),
    }
}

/// A file name, escaped, that may wrap after `/`, `_` and `-` (long names in a narrow column).
fn file_name(v: Option<&Value>) -> String {
    let escaped = v.map_or(DASH.into(), text);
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
fn swatch(colour: Option<&Value>) -> String {
    match colour.and_then(Value::as_str).filter(|c| is_hex_colour(c)) {
        Some(c) => format!("<span class=\"swatch\" style=\"background:{c}\"></span>"),
        None => String::new(),
    }
}

/// One setting's value: arrays of numbers are sizes (the build volume), shown as a × b × c.
fn setting(v: &Value) -> String {
    match v {
        Value::Null => DASH.into(),
        Value::Array(items) if !items.is_empty() && items.iter().all(Value::is_number) => {
            items.iter().map(text).collect::<Vec<_>>().join(" × ")
        }
        Value::Array(_) | Value::Object(_) => escape(&v.to_string()),
        _ => text(v),
    }
}

// ---------------------------------------------------------------------------------------
// The Pareto chart

/// One dot of the chart.
struct Point {
    cuts: u64,
    overhang_mm2: f64,
    feasible: bool,
    chosen: bool,
}

impl Point {
    /// A dot from a `pareto[]` entry, or `None` if it has no usable coordinates.
    fn from_record(e: &Value) -> Option<Point> {
        let overhang_mm2 = e
            .get("overhang_mm2")
            .and_then(Value::as_f64)
            .filter(|x| x.is_finite())?;
        Some(Point {
            cuts: e.get("cuts").and_then(Value::as_u64)?,
            overhang_mm2,
            feasible: e.get("feasible").and_then(Value::as_bool).unwrap_or(false),
            chosen: e.get("chosen").and_then(Value::as_bool).unwrap_or(false),
        })
    }
}

/// The chart as inline SVG: x = cuts (integers), y = overhang (linear, from 0).
fn pareto_svg(points: &[Point]) -> String {
    const W: f64 = 640.0;
    const H: f64 = 340.0;
    const LEFT: f64 = 72.0;
    const RIGHT: f64 = 20.0;
    const TOP: f64 = 16.0;
    const BOTTOM: f64 = 48.0;
    let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);

    // Half a cut of margin either side keeps the 0-cut dot off the y axis.
    let max_cuts = points.iter().map(|p| p.cuts).max().unwrap_or(0).max(1);
    let x_of = |c: f64| LEFT + (c + 0.5) / (max_cuts as f64 + 1.0) * pw;
    let top = points.iter().map(|p| p.overhang_mm2).fold(0.0, f64::max);
    let y_step = nice_step(if top > 0.0 { top } else { 1.0 }, 5);
    let y_max = (top / y_step).ceil().max(1.0) * y_step;
    let y_min = points.iter().map(|p| p.overhang_mm2).fold(0.0, f64::min);
    let y_min = (y_min / y_step).floor() * y_step;
    let y_of = |v: f64| TOP + (y_max - v) / (y_max - y_min) * ph;
    let digits = step_digits(y_step);

    let mut s = String::new();
    put!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {W} {H}\" width=\"{W}\" height=\"{H}\" \
         role=\"img\" aria-label=\"Overhang against number of cuts\" \
         font-family=\"system-ui, sans-serif\" font-size=\"12\">\n"
    );
    // Gridlines and y ticks.
    let mut v = y_min;
    while v <= y_max + y_step * 1e-9 {
        let y = y_of(v);
        put!(
            s,
            "<line x1=\"{LEFT}\" y1=\"{y:.1}\" x2=\"{}\" y2=\"{y:.1}\" stroke=\"#e6e6e6\"/>\
             <text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\" fill=\"#444\">{}</text>\n",
            LEFT + pw,
            LEFT - 6.0,
            y + 4.0,
            fixed(v, digits)
        );
        v += y_step;
    }
    // x ticks: every integer up to ten or so, then every k-th.
    let x_step = max_cuts.div_ceil(10).max(1);
    for c in (0..=max_cuts).step_by(x_step as usize) {
        let x = x_of(c as f64);
        put!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{}\" x2=\"{x:.1}\" y2=\"{}\" stroke=\"#444\"/>\
             <text x=\"{x:.1}\" y=\"{}\" text-anchor=\"middle\" fill=\"#444\">{c}</text>\n",
            TOP + ph,
            TOP + ph + 5.0,
            TOP + ph + 19.0
        );
    }
    // Axes and their labels.
    put!(
        s,
        "<path d=\"M{LEFT} {TOP}V{}H{}\" fill=\"none\" stroke=\"#444\"/>\n\
         <text x=\"{}\" y=\"{}\" text-anchor=\"middle\" fill=\"#222\">number of cuts</text>\n\
         <text transform=\"translate(16 {}) rotate(-90)\" text-anchor=\"middle\" fill=\"#222\">overhang (mm²)</text>\n",
        TOP + ph,
        LEFT + pw,
        LEFT + pw / 2.0,
        H - 8.0,
        TOP + ph / 2.0
    );
    // The chosen dot goes last so nothing covers it.
    let mut order: Vec<&Point> = points.iter().collect();
    order.sort_by_key(|p| p.chosen);
    for p in order {
        let (x, y) = (x_of(p.cuts as f64), y_of(p.overhang_mm2));
        let (fill, stroke) = if p.feasible {
            ("#4e79a7", "#4e79a7")
        } else {
            ("none", "#999")
        };
        let class = if p.chosen { "point chosen" } else { "point" };
        let what = format!(
            "{} {}, {} mm²{}",
            p.cuts,
            if p.cuts == 1 { "cut" } else { "cuts" },
            fixed(p.overhang_mm2, 1),
            if p.feasible { "" } else { " (breaks a limit)" }
        );
        if p.chosen {
            put!(
                s,
                "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"10\" fill=\"none\" stroke=\"#e15759\" stroke-width=\"2.5\"/>\n"
            );
        }
        put!(
            s,
            "<circle class=\"{class}\" cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"5\" fill=\"{fill}\" stroke=\"{stroke}\" \
             stroke-width=\"1.5\"><title>{what}</title></circle>\n"
        );
        if p.chosen {
            // Label to the side with more room, below the dot if it sits at the top.
            let (dx, anchor) = if x > LEFT + pw * 0.6 {
                (-14.0, "end")
            } else {
                (14.0, "start")
            };
            let dy = if y < TOP + 20.0 { 18.0 } else { -8.0 };
            put!(
                s,
                "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"{anchor}\" fill=\"#b8323f\" font-weight=\"600\">chosen: {what}</text>\n",
                x + dx,
                y + dy
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// A round tick spacing (1, 2, 2.5 or 5 × 10ⁿ) giving about `ticks` intervals over `span`.
fn nice_step(span: f64, ticks: usize) -> f64 {
    let raw = span / ticks as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let nice = [1.0, 2.0, 2.5, 5.0]
        .into_iter()
        .find(|&n| norm <= n * (1.0 + 1e-9))
        .unwrap_or(10.0);
    nice * mag
}

/// Decimals needed to print multiples of `step` exactly (0 for 500, 2 for 0.25).
fn step_digits(step: f64) -> usize {
    (0..6)
        .find(|&d| {
            let k = step * 10f64.powi(d as i32);
            (k - k.round()).abs() < 1e-6 * k.abs().max(1.0)
        })
        .unwrap_or(6)
}

// ---------------------------------------------------------------------------------------
// Values and text

/// Escapes text for HTML content and quoted attributes.
fn escape(s: &str) -> String {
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

/// A scalar as escaped text: strings as they are, numbers and booleans printed, else "—".
fn text(v: &Value) -> String {
    match v {
        Value::String(s) => escape(s),
        Value::Number(n) => n.to_string(),
        Value::Bool(b) => b.to_string(),
        _ => DASH.into(),
    }
}

/// A whole number with thousands grouped, or "—".
fn int(v: Option<&Value>) -> String {
    match v.and_then(Value::as_f64) {
        Some(x) if x.fract() == 0.0 && x.is_finite() => v
            .and_then(Value::as_u64)
            .map_or_else(|| fixed(x, 0), |n| group(&n.to_string())),
        _ => DASH.into(),
    }
}

/// A number with `decimals` decimals, or "—".
fn num(v: Option<&Value>, decimals: usize) -> String {
    v.and_then(Value::as_f64)
        .map_or(DASH.into(), |x| fixed(x, decimals))
}

/// The length of an array, or "—".
fn count(v: Option<&Value>) -> String {
    v.and_then(Value::as_array)
        .map_or(DASH.into(), |a| a.len().to_string())
}

/// The items of an array, or none.
fn array(v: Option<&Value>) -> &[Value] {
    v.and_then(Value::as_array).map_or(&[], Vec::as_slice)
}

/// Three numbers, as `[x, y, z]` sizes are stored.
fn numbers3(v: &Value) -> Option<[f64; 3]> {
    match v.as_array()?.as_slice() {
        [x, y, z] => Some([x.as_f64()?, y.as_f64()?, z.as_f64()?]),
        _ => None,
    }
}

/// Fixed decimals with thousands grouped; never "-0.0".
fn fixed(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    let s = if s.starts_with('-') && !s.bytes().any(|b| b.is_ascii_digit() && b != b'0') {
        s[1..].to_string()
    } else {
        s
    };
    group(&s)
}

/// Two decimals below 10, one above: small volumes keep their precision.
fn short(x: f64) -> String {
    fixed(x, if x.abs() < 10.0 { 2 } else { 1 })
}

/// One decimal, dropped when it is zero ("6" mm, "6.5" mm).
fn trimmed(x: f64) -> String {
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

/// `#rgb`, `#rgba`, `#rrggbb` or `#rrggbbaa`: anything else could smuggle CSS (and a
/// fetch) into a style attribute.
fn is_hex_colour(c: &str) -> bool {
    c.strip_prefix('#').is_some_and(|h| {
        matches!(h.len(), 3 | 4 | 6 | 8) && h.bytes().all(|b| b.is_ascii_hexdigit())
    })
}

/// A picture path as an escaped `src`, or `None` if it is not relative (a URL or an
/// absolute path would break the folder's portability or fetch from the network).
fn relative_src(path: &str) -> Option<String> {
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

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    fn fixture() -> Value {
        json!({
            "source": {"file": "bunny.stl", "triangles": 69664, "volume_mm3": 123456.7,
                       "overhang_mm2": {"as_given": 5000.1, "best_pose": 2772.3}, "search_triangles": 6966},
            "method": "cmaes", "seed": 1,
            "settings": {"max_cuts": 6, "population": 50, "generations": 50, "simplify": 0.1,
                         "critical_angle_deg": 45.0, "bed_tolerance_mm": 0.2, "min_piece_fraction": 0.02,
                         "build_volume_mm": [250.0, 210.0, 210.0], "overhang_tolerance": 0.05,
                         "label_pieces": true},
            "evaluations": 12000, "wall_s": 3.2,
            "cuts": [{"point": [1.0, 2.0, 3.0], "normal": [0.0, 0.0, 1.0]},
                     {"point": [1.0, 2.0, 30.0], "normal": [0.0, 1.0, 0.0]}],
            "pieces": [
                {"id": 1, "file": "bunny_piece_01.stl", "colour": "#4e79a7", "triangles": 40000,
                 "volume_mm3": 80000.0, "overhang_mm2": 10.5, "size_mm": [80.1, 60.2, 50.3],
                 "up": [0.0, 0.0, 1.0], "tilt_deg": 12.5, "rests_on": {"cut": 1},
                 "to_model": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
                 "mates": [{"piece": 2, "cut": 1}],
                 "label": {"text": "1", "cut": 1, "height_mm": 6.0, "depth_mm": 0.4},
                 "label_note": null, "picture": "pictures/piece_01.png"},
                {"id": 2, "file": "bunny_piece_02.stl", "colour": "#f28e2b", "triangles": 20000,
                 "volume_mm3": 38000.0, "overhang_mm2": 60.2, "size_mm": [70.0, 40.0, 30.0],
                 "up": [0.0, 1.0, 0.0], "tilt_deg": 90.0, "rests_on": "surface",
                 "to_model": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
                 "mates": [{"piece": 1, "cut": 1}, {"piece": 3, "cut": 2}],
                 "label": {"text": "2", "cut": 2, "height_mm": 6.5, "depth_mm": 0.4},
                 "label_note": null, "picture": "pictures/piece_02.png"},
                {"id": 3, "file": "bunny_piece_03.stl", "colour": "#e15759", "triangles": 9000,
                 "volume_mm3": 5456.7, "overhang_mm2": 11.0, "size_mm": [20.0, 15.5, 12.25],
                 "up": [0.0, 0.0, 1.0], "tilt_deg": 0.0, "rests_on": {"cut": 2},
                 "to_model": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
                 "mates": [{"piece": 2, "cut": 2}],
                 "label": null, "label_note": "cut face too small for a legible number",
                 "picture": "pictures/piece_03.png"}
            ],
            "steps": [{"step": 1, "piece": 1, "joins": []},
                      {"step": 2, "piece": 2, "joins": [{"piece": 1, "cut": 1}]},
                      {"step": 3, "piece": 3, "joins": [{"piece": 2, "cut": 2}]}],
            "pareto": [{"cuts": 0, "overhang_mm2": 2772.3, "feasible": true, "chosen": false, "genome": []},
                       {"cuts": 1, "overhang_mm2": 410.0, "feasible": true, "chosen": false, "genome": [0.5, 0.5, 0.5, 0.5, 0.5]},
                       {"cuts": 2, "overhang_mm2": 81.7, "feasible": true, "chosen": true, "genome": []},
                       {"cuts": 3, "overhang_mm2": 40.0, "feasible": false, "chosen": false, "genome": []}],
            "pictures": {"model": "pictures/model.png", "exploded": "pictures/exploded.png"},
            "overhang_mm2": 81.7, "feasible": true, "reduction": 0.97
        })
    }

    /// The `<svg>…</svg>` part of a page.
    fn svg(html: &str) -> &str {
        let start = html.find("<svg").expect("an svg");
        let end = html[start..].find("</svg>").expect("a closed svg") + start;
        &html[start..end]
    }

    #[test]
    fn fixture_renders_every_section() {
        let html = assembly_html(&fixture());
        assert!(html.starts_with("<!DOCTYPE html>"));
        for needle in [
            "<html lang=\"en\">",
            "<meta charset=\"utf-8\">",
            "<title>Assembly sheet — bunny.stl</title>",
            "@page { size: A4; margin: 12mm }",
            "print-color-adjust: exact",
            "id=\"summary\"",
            "id=\"pictures\"",
            "id=\"pieces\"",
            "id=\"cards\"",
            "id=\"steps\"",
            "id=\"pareto\"",
            "<footer>",
            "2,772.3 mm² → 81.7 mm²",
            "97.0%",
            "12,000",
            "3.2 s",
            "80.1 × 60.2 × 50.3",
            "80.0",
            "5.46",
            "cut 1 face",
            "model surface",
            "piece 1 across cut 1, piece 3 across cut 2",
            "engraved ‘1’ on cut 1 face, 6 mm high",
            "6.5 mm high",
            "cut face too small for a legible number",
            "src=\"pictures/model.png\"",
            "src=\"pictures/exploded.png\"",
            "Join <span class=\"swatch\" style=\"background:#f28e2b\"></span>piece 2 to piece 1 along cut 1.",
            "250.0 × 210.0 × 210.0",
            "label_pieces:</dt><dd>true",
        ] {
            assert!(html.contains(needle), "missing {needle:?}");
        }
        assert!(!html.contains("class=\"warning\""));
        assert!(!html.contains("<script"));
    }

    #[test]
    fn every_img_has_alt_and_size() {
        let html = assembly_html(&fixture());
        let imgs: Vec<&str> = html
            .split("<img ")
            .skip(1)
            .map(|s| &s[..s.find('>').unwrap()])
            .collect();
        assert_eq!(imgs.len(), 2 + 3);
        for img in imgs {
            assert!(img.contains("alt=\"") && !img.contains("alt=\"\""), "{img}");
            assert!(img.contains("width=\"800\" height=\"800\""), "{img}");
        }
    }

    #[test]
    fn every_piece_picture_is_an_img_src() {
        let record = fixture();
        let html = assembly_html(&record);
        for p in record["pieces"].as_array().unwrap() {
            let src = format!("<img src=\"{}\"", p["picture"].as_str().unwrap());
            assert!(html.contains(&src), "missing {src}");
        }
    }

    #[test]
    fn strings_from_the_record_are_escaped() {
        let mut record = fixture();
        let nasty = "a<b&\"c\".stl";
        record["source"]["file"] = json!(nasty);
        record["pieces"][0]["file"] = json!(nasty);
        record["method"] = json!("<b>bold</b>");
        record["pieces"][2]["label_note"] = json!("face < 6 mm & 'thin'");
        record["pieces"][1]["colour"] = json!("red;background:url(http://x/y.png)");
        record["pieces"][0]["picture"] = json!("pictures/p\"1.png");
        record["settings"]["<k>"] = json!("<v>");
        let html = assembly_html(&record);
        assert!(!html.contains(nasty));
        assert!(html.contains("a&lt;b&amp;&quot;c&quot;.stl"));
        assert!(!html.contains("<b>bold"));
        assert!(html.contains("face &lt; 6 mm &amp; &#39;thin&#39;"));
        assert!(!html.contains("url(http"));
        assert!(html.contains("src=\"pictures/p&quot;1.png\""));
        assert!(html.contains("&lt;k&gt;:</dt><dd>&lt;v&gt;"));
    }

    #[test]
    fn pictures_outside_the_folder_are_not_linked() {
        let mut record = fixture();
        record["pictures"]["model"] = json!("https://example.com/x.png");
        record["pictures"]["exploded"] = json!("/etc/x.png");
        record["pieces"][0]["picture"] = json!("pictures/piece #1.png");
        let html = assembly_html(&record);
        assert!(!html.contains("example.com"));
        assert!(!html.contains("/etc/x.png"));
        assert!(html.contains("src=\"pictures/piece%20%231.png\""));
    }

    #[test]
    fn a_sparse_or_odd_record_renders_with_dashes() {
        let odd = json!({
            "source": "bunny",
            "pieces": [1, "x", null, {"id": "one", "size_mm": [1, 2], "mates": "none", "rests_on": {"face": 2},
                                      "label": "7", "colour": 5, "picture": 3}],
            "steps": [{"joins": [{}]}, 7, {"step": -1, "piece": 2.5, "joins": "x"}],
            "pareto": [{"cuts": "x"}, {"cuts": 1}, {"cuts": 2, "overhang_mm2": -5.0, "chosen": "yes"}],
            "pictures": [],
            "settings": 5,
            "feasible": "maybe",
            "reduction": null
        });
        for record in [json!({}), json!(null), json!([1, 2]), json!("x"), odd] {
            let html = assembly_html(&record);
            assert!(html.contains(DASH));
            assert!(html.ends_with("</html>\n"));
        }
    }

    #[test]
    fn an_infeasible_result_shows_a_warning() {
        let mut record = fixture();
        record["feasible"] = json!(false);
        let html = assembly_html(&record);
        assert!(html.contains("<div class=\"warning\""));
        assert!(html.contains("<dt>All pieces printable</dt><dd>no</dd>"));
    }

    #[test]
    fn the_chosen_pareto_point_is_marked() {
        let html = assembly_html(&fixture());
        let svg = svg(&html);
        assert_eq!(svg.matches("class=\"point chosen\"").count(), 1);
        assert_eq!(svg.matches("class=\"point").count(), 4);
        assert!(svg.contains("chosen: 2 cuts, 81.7 mm²"));
        // The infeasible point is hollow.
        assert!(svg.contains("fill=\"none\" stroke=\"#999\""));
        assert!(svg.contains(">number of cuts<") && svg.contains(">overhang (mm²)<"));
    }

    #[test]
    fn one_step_item_per_step() {
        let record = fixture();
        let html = assembly_html(&record);
        assert_eq!(
            html.matches("<li class=\"step\"").count(),
            record["steps"].as_array().unwrap().len()
        );
        assert!(html.contains("<li class=\"step\" value=\"1\">Start with"));
    }

    #[test]
    fn a_join_to_several_pieces_names_them_all() {
        let mut record = fixture();
        record["steps"][2]["joins"] =
            json!([{"piece": 2, "cut": 2}, {"piece": 1, "cut": 3}, {"piece": 4, "cut": 5}]);
        let html = assembly_html(&record);
        assert!(html.contains(
            "piece 3 to piece 2 along cut 2 (and to piece 1 along cut 3, and to piece 4 along cut 5)."
        ));
    }

    #[test]
    fn numbers_are_formatted_for_people() {
        assert_eq!(fixed(1234567.891, 1), "1,234,567.9");
        assert_eq!(fixed(-0.04, 1), "0.0");
        assert_eq!(fixed(-1234.0, 0), "-1,234");
        assert_eq!(trimmed(6.0), "6");
        assert_eq!(short(0.456), "0.46");
        assert_eq!(int(Some(&json!(12000))), "12,000");
        assert_eq!(int(Some(&json!(1.5))), DASH);
        assert_eq!(nice_step(2772.3, 5), 1000.0);
        assert_eq!(nice_step(81.7, 5), 20.0);
        assert_eq!(step_digits(0.25), 2);
        assert_eq!(step_digits(500.0), 0);
    }

    /// Writes the fixture's sheet to the temp folder for a look in a browser:
    /// `cargo test --release --lib sheet -- --ignored`.
    #[test]
    #[ignore = "writes a file for viewing"]
    fn write_fixture_for_viewing() {
        let path = std::env::temp_dir().join("sheet_fixture.html");
        std::fs::write(&path, assembly_html(&fixture())).unwrap();
        eprintln!("wrote {}", path.display());
    }
}
