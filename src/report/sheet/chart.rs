//! The sheet's chart of the Pareto front: inline SVG, cuts against overhang.

use std::fmt::Write;

use super::format::fixed;
use crate::report::ParetoPoint;

/// The chart as inline SVG: x = cuts (integers), y = overhang (linear, from 0).
pub(super) fn pareto_svg(points: &[&ParetoPoint]) -> String {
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
    let mut order: Vec<&ParetoPoint> = points.to_vec();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        assert_eq!(nice_step(2772.3, 5), 1000.0);
        assert_eq!(nice_step(81.7, 5), 20.0);
        assert_eq!(step_digits(0.25), 2);
        assert_eq!(step_digits(500.0), 0);
    }
}
