//! The sheet's slicing section: the support saved, and the G-code of each piece and plate.

use std::fmt::Write;

use super::format::{DASH, duration_text, escape, file_name, fixed, int, num, short};
use crate::report::{Slicing, SupportRecord};

/// (6) What the slicer made of the pieces, when they were sliced; nothing otherwise.
pub(super) fn slicing(s: Option<&Slicing>) -> String {
    let Some(s) = s else {
        return String::new();
    };
    let mut out = String::from("<section id=\"slicing\">\n<h2>Slicing</h2>\n");
    let s = match s {
        Slicing::Failed { reason } => {
            put!(
                out,
                "<p class=\"warning\">Slicing failed: {}. The pieces are complete; slice \
                 them by hand.</p>\n</section>\n",
                escape(reason)
            );
            return out;
        }
        Slicing::Ok(s) => s,
    };
    put!(
        out,
        "<p>Sliced by {} with {}.</p>\n",
        escape(&s.slicer),
        match &s.profile {
            Some(p) => format!("the profile <span class=\"file\">{}</span>", escape(p)),
            None => "cleave’s profile for the build volume".to_owned(),
        }
    );
    if let Some(sup) = &s.support {
        out.push_str(&saving_table(sup));
    }
    let pieces: Vec<Row> = s
        .pieces
        .iter()
        .map(|p| Row {
            name: int(p.piece),
            gcode: &p.gcode,
            filament_mm: p.filament_mm,
            filament_cm3: p.filament_cm3,
            time_s: p.time_s,
            support_cm3: p.support_cm3,
        })
        .collect();
    out.push_str(&gcode_table("Piece", &pieces, true));
    if !s.plates.is_empty() {
        put!(
            out,
            "<p>Plates: the pieces arranged to print together, as few beds as they fit.</p>\n"
        );
        let plates: Vec<Row> = s
            .plates
            .iter()
            .map(|p| {
                let on: Vec<String> = p.pieces.iter().map(ToString::to_string).collect();
                Row {
                    name: format!("{} (pieces {})", int(p.plate), on.join(", ")),
                    gcode: &p.gcode,
                    filament_mm: p.filament_mm,
                    filament_cm3: p.filament_cm3,
                    time_s: p.time_s,
                    support_cm3: None,
                }
            })
            .collect();
        out.push_str(&gcode_table("Plate", &plates, false));
    }
    out.push_str("</section>\n");
    out
}

/// The uncut model with support against the pieces without.
fn saving_table(s: &SupportRecord) -> String {
    let mut out = String::from(
        "<table class=\"saving\">\n<thead><tr><th></th><th class=\"num\">Uncut, best pose, \
         with support</th><th class=\"num\">Pieces</th><th class=\"num\">Saved</th></tr></thead>\n<tbody>\n",
    );
    put!(
        out,
        "<tr><th>Support material (cm³)</th><td class=\"num\">{}</td><td class=\"num\">{}</td>\
         <td class=\"num\">{} ({} %)</td></tr>\n",
        short(s.support_before_cm3),
        short(s.support_after_cm3),
        short(s.saving_cm3),
        fixed(s.saving_pct, 1),
    );
    if let Some(given) = s.support_as_given_cm3 {
        put!(
            out,
            "<tr><th>Support, uncut as designed (+Z up)</th><td class=\"num\">{}</td><td></td><td></td></tr>\n",
            short(given)
        );
    }
    put!(
        out,
        "<tr><th>Filament (cm³)</th><td class=\"num\">{}</td><td class=\"num\">{}</td><td></td></tr>\n",
        short(s.filament_before_cm3),
        short(s.filament_after_cm3),
    );
    put!(
        out,
        "<tr><th>Print time</th><td class=\"num\">{}</td><td class=\"num\">{}</td><td></td></tr>\n",
        duration_text(s.time_before_s),
        duration_text(s.time_after_s),
    );
    out.push_str(
        "</tbody>\n</table>\n<p class=\"note\">Support as the slicer generates it: the uncut \
         model in its best stable pose, and each piece in its print pose (the pieces print \
         without; their figures are without support).</p>\n",
    );
    out
}

/// One G-code file as a table row shows it.
struct Row<'a> {
    name: String,
    gcode: &'a str,
    filament_mm: f64,
    filament_cm3: f64,
    time_s: Option<f64>,
    /// The support it would need if sliced with support (pieces only).
    support_cm3: Option<f64>,
}

/// One row per G-code file, with a support column for the pieces.
fn gcode_table(what: &str, rows: &[Row], support: bool) -> String {
    let mut out = format!(
        "<table>\n<thead><tr><th>{what}</th><th>G-code</th><th class=\"num\">Filament (m)</th>\
         <th class=\"num\">Filament (cm³)</th><th class=\"num\">Time</th>{}</tr></thead>\n<tbody>\n",
        if support {
            "<th class=\"num\">Support if enabled (cm³)</th>"
        } else {
            ""
        }
    );
    if rows.is_empty() {
        put!(out, "<tr><td colspan=\"6\">{DASH}</td></tr>\n");
    }
    for row in rows {
        let extra = if support {
            format!(
                "<td class=\"num\">{}</td>",
                row.support_cm3.map_or(DASH.into(), short)
            )
        } else {
            String::new()
        };
        put!(
            out,
            "<tr><td class=\"num\">{}</td><td class=\"file\">{}</td><td class=\"num\">{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{}</td>{extra}</tr>\n",
            row.name,
            file_name(row.gcode),
            num(Some(row.filament_mm / 1000.0), 2),
            short(row.filament_cm3),
            row.time_s.map_or(DASH.into(), duration_text),
        );
    }
    out.push_str("</tbody>\n</table>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_section_without_slicing() {
        assert_eq!(slicing(None), "");
    }

    #[test]
    fn a_failure_is_stated_with_its_reason_escaped() {
        let html = slicing(Some(&Slicing::failed("piece 2 <x>: killed")));
        assert!(
            html.contains("Slicing failed: piece 2 &lt;x&gt;: killed"),
            "{html}"
        );
    }

    #[test]
    fn the_saving_and_every_file_are_shown() {
        let s: Slicing = serde_json::from_value(serde_json::json!({
            "status": "ok", "slicer": "PrusaSlicer-2.5.0", "profile": null, "wall_s": 3.5,
            "pieces": [
                {"piece": 1, "gcode": "gcode/m-01.gcode", "filament_mm": 1234.5, "filament_cm3": 2.97, "time_s": 725, "support_cm3": 0.0},
                {"piece": 2, "gcode": "gcode/m-02.gcode", "filament_mm": 999.0, "filament_cm3": 2.4, "time_s": 7300, "support_cm3": 0.1},
            ],
            "plates": [{"plate": 1, "gcode": "gcode/m-plate-1.gcode", "pieces": [1, 2], "filament_mm": 2240.0, "filament_cm3": 5.4, "time_s": 8000}],
            "original": null,
            "support": {"support_before_cm3": 6.94, "support_as_given_cm3": null, "support_after_cm3": 0.1, "saving_cm3": 6.84, "saving_pct": 98.56,
                        "filament_before_cm3": 15.73, "filament_after_cm3": 5.37, "time_before_s": 4400, "time_after_s": 8025},
        }))
        .unwrap();
        let html = slicing(Some(&s));
        for needle in [
            "6.94",
            "6.84 (98.6 %)",
            "15.7",
            "1 h 13 min",
            "2 h 13 min",
            "12 min 05 s",
            "01.gcode",
            "plate-<wbr>1.gcode",
            "1 (pieces 1, 2)",
            "1.23",
        ] {
            assert!(html.contains(needle), "{needle} missing in {html}");
        }
    }
}
