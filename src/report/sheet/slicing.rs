//! The sheet's slicing section: the support saved, and the G-code of each piece and plate.

use std::fmt::Write;

use serde_json::Value;

use super::{DASH, array, escape, file_name, fixed, int, short, text};

/// (6) What the slicer made of the pieces, when they were sliced; nothing otherwise.
pub(super) fn slicing(r: &Value) -> String {
    let Some(s) = r.get("slicing") else {
        return String::new();
    };
    let mut out = String::from("<section id=\"slicing\">\n<h2>Slicing</h2>\n");
    if s.get("status").and_then(Value::as_str) != Some("ok") {
        let reason = s.get("reason").map_or(DASH.into(), text);
        put!(
            out,
            "<p class=\"warning\">Slicing failed: {reason}. The pieces are complete; slice \
             them by hand.</p>\n</section>\n"
        );
        return out;
    }
    put!(
        out,
        "<p>Sliced by {} with {}.</p>\n",
        s.get("slicer").map_or(DASH.into(), text),
        match s.get("profile").and_then(Value::as_str) {
            Some(p) => format!("the profile <span class=\"file\">{}</span>", escape(p)),
            None => "cleave’s profile for the build volume".to_owned(),
        }
    );
    if let Some(sup) = s.get("support").filter(|v| v.is_object()) {
        out.push_str(&saving_table(sup));
    }
    out.push_str(&gcode_table(
        "Piece",
        array(s.get("pieces")),
        |p| int(p.get("piece")),
        true,
    ));
    let plates = array(s.get("plates"));
    if !plates.is_empty() {
        put!(
            out,
            "<p>Plates: the pieces arranged to print together, as few beds as they fit.</p>\n"
        );
        out.push_str(&gcode_table(
            "Plate",
            plates,
            |p| {
                let on: Vec<String> = array(p.get("pieces")).iter().map(text).collect();
                format!("{} (pieces {})", int(p.get("plate")), on.join(", "))
            },
            false,
        ));
    }
    out.push_str("</section>\n");
    out
}

/// The uncut model with support against the pieces without.
fn saving_table(s: &Value) -> String {
    let cm3 = |key: &str| s.get(key).and_then(Value::as_f64);
    let cell = |v: Option<f64>| v.map_or(DASH.into(), short);
    let (before, after) = (cm3("support_before_cm3"), cm3("support_after_cm3"));
    let saved = match (cm3("saving_cm3"), cm3("saving_pct")) {
        (Some(c), Some(p)) => format!("{} ({} %)", short(c), fixed(p, 1)),
        _ => DASH.into(),
    };
    let time = |key: &str| {
        s.get(key)
            .and_then(Value::as_f64)
            .map_or(DASH.into(), duration_text)
    };
    let mut out = String::from(
        "<table class=\"saving\">\n<thead><tr><th></th><th class=\"num\">Uncut, best pose, \
         with support</th><th class=\"num\">Pieces</th><th class=\"num\">Saved</th></tr></thead>\n<tbody>\n",
    );
    put!(
        out,
        "<tr><th>Support material (cm³)</th><td class=\"num\">{}</td><td class=\"num\">{}</td>\
         <td class=\"num\">{saved}</td></tr>\n",
        cell(before),
        cell(after),
    );
    if let Some(given) = cm3("support_as_given_cm3") {
        put!(
            out,
            "<tr><th>Support, uncut as designed (+Z up)</th><td class=\"num\">{}</td><td></td><td></td></tr>\n",
            short(given)
        );
    }
    put!(
        out,
        "<tr><th>Filament (cm³)</th><td class=\"num\">{}</td><td class=\"num\">{}</td><td></td></tr>\n",
        cell(cm3("filament_before_cm3")),
        cell(cm3("filament_after_cm3")),
    );
    put!(
        out,
        "<tr><th>Print time</th><td class=\"num\">{}</td><td class=\"num\">{}</td><td></td></tr>\n",
        time("time_before_s"),
        time("time_after_s"),
    );
    out.push_str(
        "</tbody>\n</table>\n<p class=\"note\">Support as the slicer generates it: the uncut \
         model in its best stable pose, and each piece in its print pose (the pieces print \
         without; their figures are without support).</p>\n",
    );
    out
}

/// One row per G-code file.
fn gcode_table(
    what: &str,
    rows: &[Value],
    name: impl Fn(&Value) -> String,
    support: bool,
) -> String {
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
        let metres = row
            .get("filament_mm")
            .and_then(Value::as_f64)
            .map_or(DASH.into(), |mm| fixed(mm / 1000.0, 2));
        let cm3 = row
            .get("filament_cm3")
            .and_then(Value::as_f64)
            .map_or(DASH.into(), short);
        let time = row
            .get("time_s")
            .and_then(Value::as_f64)
            .map_or(DASH.into(), duration_text);
        let extra = if support {
            let s = row
                .get("support_cm3")
                .and_then(Value::as_f64)
                .map_or(DASH.into(), short);
            format!("<td class=\"num\">{s}</td>")
        } else {
            String::new()
        };
        put!(
            out,
            "<tr><td class=\"num\">{}</td><td class=\"file\">{}</td><td class=\"num\">{metres}</td>\
             <td class=\"num\">{cm3}</td><td class=\"num\">{time}</td>{extra}</tr>\n",
            name(row),
            file_name(row.get("gcode")),
        );
    }
    out.push_str("</tbody>\n</table>\n");
    out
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
    use serde_json::json;

    #[test]
    fn no_section_without_slicing() {
        assert_eq!(slicing(&json!({})), "");
    }

    #[test]
    fn a_failure_is_stated_with_its_reason_escaped() {
        let html =
            slicing(&json!({"slicing": {"status": "failed", "reason": "piece 2 <x>: killed"}}));
        assert!(
            html.contains("Slicing failed: piece 2 &lt;x&gt;: killed"),
            "{html}"
        );
    }

    #[test]
    fn the_saving_and_every_file_are_shown() {
        let html = slicing(&json!({"slicing": {
            "status": "ok", "slicer": "PrusaSlicer-2.5.0", "profile": null,
            "pieces": [
                {"piece": 1, "gcode": "gcode/m-01.gcode", "filament_mm": 1234.5, "filament_cm3": 2.97, "time_s": 725, "support_cm3": 0.0},
                {"piece": 2, "gcode": "gcode/m-02.gcode", "filament_mm": 999.0, "filament_cm3": 2.4, "time_s": 7300, "support_cm3": 0.1},
            ],
            "plates": [{"plate": 1, "gcode": "gcode/m-plate-1.gcode", "pieces": [1, 2], "filament_mm": 2240.0, "filament_cm3": 5.4, "time_s": 8000}],
            "support": {"support_before_cm3": 6.94, "support_after_cm3": 0.1, "saving_cm3": 6.84, "saving_pct": 98.56,
                        "filament_before_cm3": 15.73, "filament_after_cm3": 5.37, "time_before_s": 4400, "time_after_s": 8025},
        }}));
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
