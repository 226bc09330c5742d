//! `assembly.html`: the sheet a user reads at the printer, a bag of printed parts in hand.
//!
//! It is rendered from the record alone, so the two can never disagree; a value the
//! record does not have shows as "—". The page is self-contained (inline CSS and SVG, no
//! scripts, fonts or fetches) and prints on A4.

use std::fmt::Write;

use super::{ParetoPoint, PieceRecord, Record, RestsOn};

/// Appends formatted text to a `String`; writing to a `String` cannot fail.
macro_rules! put {
    ($out:expr, $($arg:tt)*) => {
        let _ = write!($out, $($arg)*);
    };
}

mod chart;
mod format;
mod slicing;
mod style;

pub use format::duration_text;
use format::{DASH, escape, file_name, fixed, int, relative_src, short, swatch, trimmed};

/// Side of every picture the record refers to, in pixels.
const PICTURE_PX: u32 = 800;

/// The assembly sheet: a self-contained HTML page rendered only from the record.
pub fn assembly_html(record: &Record) -> String {
    let source = escape(&record.source.file);
    let mut out = String::new();
    put!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>Assembly sheet — {source}</title>\n<style>{}</style>\n</head>\n<body>\n\
         <header><h1>Assembly sheet</h1><p class=\"subtitle\">{source}</p></header>\n",
        style::CSS
    );
    out.push_str(&summary(record));
    out.push_str(&pictures(record));
    out.push_str(&pieces_table(record));
    out.push_str(&piece_cards(record));
    out.push_str(&steps(record));
    out.push_str(&slicing::slicing(record.slicing.as_ref()));
    out.push_str(&pareto(record));
    out.push_str(&footer(record));
    out.push_str("</body>\n</html>\n");
    out
}

// ---------------------------------------------------------------------------------------
// Sections

/// What repair did, in one line: "2 holes closed (41.3 mm²), 3 faces removed; 1 shell,
/// 12.3 cm³".
fn repair_text(rep: &crate::mesh::RepairReport, volume_mm3: f64) -> String {
    let count =
        |n: usize, one: &str, many: &str| format!("{n} {}", if n == 1 { one } else { many });
    let mut done = Vec::new();
    if rep.holes_filled > 0 {
        done.push(format!(
            "{} closed ({} mm²)",
            count(rep.holes_filled, "hole", "holes"),
            fixed(rep.filled_area_mm2, 1)
        ));
    }
    if rep.faces_removed > 0 {
        done.push(format!(
            "{} removed",
            count(rep.faces_removed, "face", "faces")
        ));
    }
    if rep.vertices_welded > 0 {
        done.push(format!(
            "{} welded",
            count(rep.vertices_welded, "corner", "corners")
        ));
    }
    if rep.flipped > 0 {
        done.push(format!(
            "{} turned over",
            count(rep.flipped, "face", "faces")
        ));
    }
    format!(
        "{}; {}, {} cm³",
        if done.is_empty() {
            "nothing changed".to_owned()
        } else {
            done.join(", ")
        },
        count(rep.shells, "shell", "shells"),
        fixed(volume_mm3 / 1000.0, 1)
    )
}

/// (1) The facts a user checks first, and a warning if not every piece is printable.
fn summary(r: &Record) -> String {
    let mm2 = |x: f64| format!("{} mm²", fixed(x, 1));
    let mut rows = vec![
        ("Source file", escape(&r.source.file)),
        ("Pieces", r.pieces.len().to_string()),
        (
            "Overhang",
            format!(
                "{} → {}",
                mm2(r.source.overhang_mm2.best_pose),
                mm2(r.overhang_mm2)
            ),
        ),
        ("Reduction", format!("{}%", fixed(r.reduction * 100.0, 1))),
        ("Method", escape(&method_name(r))),
        ("Seed", int(r.seed)),
        ("Evaluations", int(r.evaluations)),
        ("Time", format!("{} s", fixed(r.wall_s, 1))),
        (
            "All pieces printable",
            if r.feasible { "yes" } else { "no" }.into(),
        ),
    ];
    if let Some(repair) = &r.source.repair {
        rows.insert(
            1,
            (
                "Repaired",
                escape(&repair_text(repair, r.source.volume_mm3)),
            ),
        );
    }
    let mut out = String::from("<section id=\"summary\">\n<h2>Summary</h2>\n");
    if !r.feasible {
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

/// The method as the record spells it.
fn method_name(r: &Record) -> String {
    serde_json::to_value(r.method)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| DASH.into())
}

/// (2) The whole model and the exploded view, large.
fn pictures(r: &Record) -> String {
    let mut out = String::from("<section id=\"pictures\">\n<h2>Pictures</h2>\n");
    out.push_str(&figure(
        &r.pictures.model,
        "The whole model with its pieces in colour and numbered",
        "The whole model. Each piece has its own colour and number, matching the table below.",
        "",
    ));
    out.push_str(&figure(
        &r.pictures.exploded,
        "Exploded view of the pieces with the cut planes",
        "Exploded view: the pieces pulled apart along their cuts, with the cut planes shown.",
        "",
    ));
    out.push_str("</section>\n");
    out
}

/// (3) One row per piece: what it is, how big, how to print it, what it joins.
fn pieces_table(r: &Record) -> String {
    let mut out = String::from(
        "<section id=\"pieces\">\n<h2>Pieces</h2>\n<table>\n<thead><tr><th>Piece</th><th>File</th>\
         <th class=\"num\">Size (mm)</th><th class=\"num\">Volume (cm³)</th>\
         <th class=\"num\">Overhang (mm²)</th><th>Print orientation</th><th>Mates</th>\
         <th>Label</th></tr></thead>\n<tbody>\n",
    );
    if r.pieces.is_empty() {
        put!(out, "<tr><td colspan=\"8\">{DASH}</td></tr>\n");
    }
    for p in &r.pieces {
        let [x, y, z] = p.size_mm;
        put!(
            out,
            "<tr><td class=\"num\">{}{}</td><td class=\"file\">{}</td><td class=\"num\">{} × {} × {}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            swatch(Some(&p.colour)),
            int(p.id),
            file_name(&p.file),
            fixed(x, 1),
            fixed(y, 1),
            fixed(z, 1),
            short(p.volume_mm3 / 1000.0),
            fixed(p.overhang_mm2, 1),
            orientation(p),
            mates(p),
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
fn piece_cards(r: &Record) -> String {
    let mut out = String::from(
        "<section id=\"cards\">\n<h2>Each piece as printed</h2>\n<p>Each piece in the pose it \
         prints in; red marks the overhang that remains.</p>\n<div class=\"cards\">\n",
    );
    if r.pieces.is_empty() {
        put!(out, "<p>{DASH}</p>\n");
    }
    for p in &r.pieces {
        let id = int(p.id);
        let caption = format!(
            "{}<strong>Piece {id}</strong> · <span class=\"file\">{}</span> · overhang {} mm²",
            swatch(Some(&p.colour)),
            file_name(&p.file),
            fixed(p.overhang_mm2, 1),
        );
        let alt = format!("Piece {id} in its print pose; red marks remaining overhang");
        out.push_str(&figure(&p.picture, &alt, &caption, "card"));
    }
    out.push_str("</div>\n</section>\n");
    out
}

/// (5) The assembly order, one join per step (plus any extra cuts the piece closes).
fn steps(r: &Record) -> String {
    let mut out = String::from("<section id=\"steps\">\n<h2>Assembly</h2>\n");
    if r.steps.is_empty() {
        put!(out, "<p>{DASH}</p>\n</section>\n");
        return out;
    }
    let colour_of = |id: usize| {
        r.pieces
            .iter()
            .find(|p| p.id == id)
            .map(|p| p.colour.as_str())
    };
    out.push_str("<ol class=\"steps\">\n");
    for s in &r.steps {
        let who = format!("{}piece {}", swatch(colour_of(s.piece)), int(s.piece));
        let body = match s.joins.split_first() {
            None => format!("Start with {who}."),
            Some((first, rest)) => {
                let along = |j: &super::Join| format!("piece {} along cut {}", j.piece, j.cut);
                let mut t = format!("Join {who} to {}", along(first));
                if !rest.is_empty() {
                    let more: Vec<String> =
                        rest.iter().map(|j| format!("to {}", along(j))).collect();
                    put!(t, " (and {})", more.join(", and "));
                }
                t + "."
            }
        };
        let pins: Vec<String> = s
            .pins
            .iter()
            .map(|p| {
                format!(
                    "{} pin{} of {:.1} mm into piece {}",
                    p.count,
                    if p.count == 1 { "" } else { "s" },
                    p.diameter_mm,
                    p.into
                )
            })
            .collect();
        let body = match body.strip_prefix("Join ") {
            Some(rest) if !pins.is_empty() => {
                format!("Press {}, then join {rest}", pins.join(" and "))
            }
            _ => body,
        };
        // The record's own number, so the sheet and the JSON name the same step.
        put!(out, "<li class=\"step\" value=\"{}\">{body}</li>\n", s.step);
    }
    out.push_str("</ol>\n");
    out.push_str(&fit(r));
    out.push_str("</section>\n");
    out
}

/// The pins to print, the joints left to glue, and how to change the fit.
fn fit(r: &Record) -> String {
    let mut out = String::new();
    if !r.pins.is_empty() {
        let list: Vec<String> = r
            .pins
            .iter()
            .map(|p| {
                format!(
                    "{} × {:.1} mm × {:.1} mm (<code>{}</code>)",
                    p.count,
                    p.diameter_mm,
                    p.length_mm,
                    escape(&p.file)
                )
            })
            .collect();
        put!(out, "<p class=\"pins\">Pins: {}.</p>\n", list.join(", "));
        let clearance = r.settings.connectors.map_or(0.15, |c| c.clearance_mm);
        put!(
            out,
            "<p class=\"hint\">Pins too tight? Raise <code>clearance_mm</code> in \
             <code>[connectors]</code> (now {clearance:.2} mm) by 0.05; too loose, lower it.</p>\n"
        );
    }
    let glued: Vec<String> = r
        .joints
        .iter()
        .filter(|j| j.connectors == 0)
        .map(|j| {
            format!(
                "pieces {} and {} along cut {}",
                j.pieces[0], j.pieces[1], j.cut
            )
        })
        .collect();
    if !glued.is_empty() {
        put!(
            out,
            "<p class=\"glued\">No room for a pin, glue only: {}.</p>\n",
            glued.join("; ")
        );
    }
    out
}

/// (6) The trade-off the search found, with the decomposition on this sheet marked.
fn pareto(r: &Record) -> String {
    let mut out = String::from("<section id=\"pareto\">\n<h2>Cuts versus overhang</h2>\n");
    let points: Vec<&ParetoPoint> = r
        .pareto
        .iter()
        .filter(|p| p.overhang_mm2.is_finite())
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
        chart::pareto_svg(&points)
    );
    out
}

/// (7) The settings the run used, so it can be repeated, under their names in the record.
fn footer(r: &Record) -> String {
    let mut out = String::from("<footer>\n<strong>Settings</strong>\n<dl>\n");
    let settings = serde_json::to_value(r.settings).unwrap_or_default();
    for (k, v) in settings.as_object().into_iter().flatten() {
        put!(
            out,
            "<div><dt>{}:</dt><dd>{}</dd></div>\n",
            escape(k),
            setting(v)
        );
    }
    out.push_str("</dl>\n</footer>\n");
    out
}

// ---------------------------------------------------------------------------------------
// Pieces of sections

/// A figure with the picture at `path`, or a placeholder if the path is not usable.
fn figure(path: &str, alt: &str, caption_html: &str, class: &str) -> String {
    let class = if class.is_empty() {
        String::new()
    } else {
        format!(" class=\"{class}\"")
    };
    let picture = match relative_src(path) {
        Some(src) => format!(
            "<img src=\"{src}\" alt=\"{}\" width=\"{PICTURE_PX}\" height=\"{PICTURE_PX}\">",
            escape(alt)
        ),
        None => format!("<div class=\"missing\">{DASH}</div>"),
    };
    format!("<figure{class}>{picture}<figcaption>{caption_html}</figcaption></figure>\n")
}

/// How a piece goes on the bed: its tilt from the model's up and the face it rests on.
fn orientation(p: &PieceRecord) -> String {
    let rests = match p.rests_on {
        RestsOn::Surface => "model surface".to_string(),
        RestsOn::Cut(cut) => format!("cut {cut} face"),
    };
    format!("tilt {}°, rests on {rests}", fixed(p.tilt_deg, 1))
}

/// "piece 2 across cut 1, …", "none" for a piece with no mates.
fn mates(p: &PieceRecord) -> String {
    if p.mates.is_empty() {
        return "none".into();
    }
    let parts: Vec<String> = p
        .mates
        .iter()
        .map(|m| format!("piece {} across cut {}", m.piece, m.cut))
        .collect();
    parts.join(", ")
}

/// The engraved number, or the record's note on why there is none.
fn label(p: &PieceRecord) -> String {
    let engraved = p.label.as_ref().map(|l| {
        format!(
            "engraved ‘{}’ on cut {} face, {} mm high",
            escape(&l.text),
            l.cut,
            trimmed(l.height_mm)
        )
    });
    let note = p.label_note.as_deref().map(escape);
    match (engraved, note) {
        (Some(e), Some(n)) => format!("{e} ({n})"),
        (Some(e), None) => e,
        (None, Some(n)) => n,
        (None, None) => DASH.into(),
    }
}

/// One setting's value: arrays of numbers are sizes (the build volume), shown as a × b × c.
fn setting(v: &serde_json::Value) -> String {
    use serde_json::Value;
    match v {
        Value::Null => DASH.into(),
        Value::String(s) => escape(s),
        Value::Array(items) if !items.is_empty() && items.iter().all(Value::is_number) => items
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(" × "),
        _ => escape(&v.to_string()),
    }
}

#[cfg(test)]
mod tests;
