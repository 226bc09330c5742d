//! Seven-segment digits as polygons: the piece numbers engraved into cut faces and drawn
//! on the assembly pictures, so the number a user sees on the sheet is the very shape
//! on the part.
//!
//! Segments are convex hexagons that never touch one another. Engraving cuts each one
//! as its own hole into a cap polygon, which stays simple; a stroked font would need
//! polygon unions first.

use glam::DVec2;

/// Width of one digit, in units of the digit height.
pub const DIGIT_WIDTH: f64 = 0.6;
/// Advance from one digit to the next, in units of the digit height.
pub const DIGIT_ADVANCE: f64 = 0.8;
/// Thickness of a segment, in units of the digit height.
const STROKE: f64 = 0.14;
/// Space between the ends of neighbouring segments.
const GAP: f64 = 0.035;

/// Segments lit per digit, as bits a..g (a = top, then clockwise, g = middle).
const SEGMENTS: [u8; 10] = [
    0b011_1111, // 0: a b c d e f
    0b000_0110, // 1: b c
    0b101_1011, // 2: a b d e g
    0b100_1111, // 3: a b c d g
    0b110_0110, // 4: b c f g
    0b110_1101, // 5: a c d f g
    0b111_1101, // 6: a c d e f g
    0b000_0111, // 7: a b c
    0b111_1111, // 8
    0b110_1111, // 9: a b c d f g
];

/// Width of `text` set in digits of height 1 (0 for no digits).
pub fn text_width(text: &str) -> f64 {
    let n = text.chars().filter(char::is_ascii_digit).count();
    if n == 0 {
        0.0
    } else {
        (n - 1) as f64 * DIGIT_ADVANCE + DIGIT_WIDTH
    }
}

/// The segments of the digits in `text` (other characters are skipped), each a convex
/// polygon wound counter-clockwise, for a height of 1 with the text's bottom-left corner
/// at the origin.
pub fn outline(text: &str) -> Vec<Vec<DVec2>> {
    let (w, t, g) = (DIGIT_WIDTH, STROKE, GAP);
    let (left, right) = (t / 2.0, w - t / 2.0);
    let (bottom, middle, top) = (t / 2.0, 0.5, 1.0 - t / 2.0);
    // a, b, c, d, e, f, g as (start, end) of the centre line.
    let lines = [
        (DVec2::new(left, top), DVec2::new(right, top)),
        (DVec2::new(right, middle), DVec2::new(right, top)),
        (DVec2::new(right, bottom), DVec2::new(right, middle)),
        (DVec2::new(left, bottom), DVec2::new(right, bottom)),
        (DVec2::new(left, bottom), DVec2::new(left, middle)),
        (DVec2::new(left, middle), DVec2::new(left, top)),
        (DVec2::new(left, middle), DVec2::new(right, middle)),
    ];
    let mut polygons = Vec::new();
    for (i, digit) in text.chars().filter_map(|c| c.to_digit(10)).enumerate() {
        let shift = DVec2::new(i as f64 * DIGIT_ADVANCE, 0.0);
        for (s, &(a, b)) in lines.iter().enumerate() {
            if SEGMENTS[digit as usize] & (1 << s) != 0 {
                polygons.push(segment(a + shift, b + shift, t, g));
            }
        }
    }
    polygons
}

/// A hexagon along `a → b` with pointed ends, shortened by `gap` at both ends.
fn segment(a: DVec2, b: DVec2, thickness: f64, gap: f64) -> Vec<DVec2> {
    let dir = (b - a).normalize();
    let (a, b) = (a + dir * gap, b - dir * gap);
    let half = thickness / 2.0;
    let side = dir.perp() * half;
    let along = dir * half;
    // Counter-clockwise: a's tip, along the right side, b's tip, back along the left.
    vec![
        a,
        a + along - side,
        b - along - side,
        b,
        b - along + side,
        a + along + side,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area2(p: &[DVec2]) -> f64 {
        (0..p.len())
            .map(|i| p[i].perp_dot(p[(i + 1) % p.len()]))
            .sum()
    }

    #[test]
    fn every_digit_has_its_segments_wound_counter_clockwise() {
        let counts = [6, 2, 5, 5, 4, 5, 6, 3, 7, 6];
        for (d, &n) in counts.iter().enumerate() {
            let polys = outline(&d.to_string());
            assert_eq!(polys.len(), n, "digit {d}");
            assert!(polys.iter().all(|p| area2(p) > 0.0));
        }
        assert_eq!(outline("12").len(), 7);
        assert!(outline("x").is_empty());
    }

    #[test]
    fn segments_stay_inside_the_text_box_and_apart() {
        let polys = outline("88");
        let width = text_width("88");
        for p in &polys {
            for q in p {
                assert!(
                    q.x >= -1e-12 && q.x <= width + 1e-12 && q.y >= -1e-12 && q.y <= 1.0 + 1e-12
                );
            }
        }
        // No vertex of one segment comes close to another segment's vertices.
        for (i, p) in polys.iter().enumerate() {
            for q in &polys[i + 1..] {
                let d = p
                    .iter()
                    .flat_map(|a| q.iter().map(move |b| a.distance(*b)))
                    .fold(f64::INFINITY, f64::min);
                assert!(d > GAP / 2.0, "{d}");
            }
        }
    }
}
