//! A small software renderer for the assembly pictures: orthographic 3/4 views, Lambert
//! shading and a depth buffer.
//!
//! tiny-skia draws the 2D parts (bed, outlines, numbers) with antialiasing but has no
//! depth test, so triangles are rasterised here, straight into its pixmap.

use glam::{DVec2, DVec3};
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

use crate::mesh::Mesh;

/// An sRGB colour without alpha.
pub type Rgb = [u8; 3];

/// An orthographic view: world points to pixels and depth.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    right: DVec3,
    up: DVec3,
    /// Unit vector from the scene toward the viewer.
    toward: DVec3,
    scale: f64,
    /// World point at the image centre, in (right, up) coordinates.
    centre: DVec2,
    half_size: f64,
    /// Pixel offset of the image centre.
    shift: DVec2,
}

impl Camera {
    /// A 3/4 view from above with `up` vertical on the image, framing `points` in a
    /// square image of `size` pixels with a margin of `margin` (fraction of the size).
    pub fn three_quarter(
        up: DVec3,
        points: impl Iterator<Item = DVec3>,
        size: u32,
        margin: f64,
    ) -> Camera {
        Camera::looking(up, 25.0, points, size, margin)
    }

    /// Like [`Camera::three_quarter`] from `elevation_deg` above the horizon (negative:
    /// from below, where the faces that overhang can be seen).
    pub fn looking(
        up: DVec3,
        elevation_deg: f64,
        points: impl Iterator<Item = DVec3>,
        size: u32,
        margin: f64,
    ) -> Camera {
        let up = up.normalize_or(DVec3::Z);
        // The model's own x axis, levelled, faces the viewer's left-front: views of
        // the same model come out turned the same way.
        let mut level = DVec3::X - up * up.dot(DVec3::X);
        if level.length_squared() < 1e-6 {
            level = DVec3::Y - up * up.dot(DVec3::Y);
        }
        let level = level.normalize();
        let side = up.cross(level);
        let (azimuth, elevation) = (35f64.to_radians(), elevation_deg.to_radians());
        let toward =
            (level * azimuth.cos() + side * azimuth.sin()) * elevation.cos() + up * elevation.sin();
        let screen_up = (up - toward * up.dot(toward)).normalize();
        let right = screen_up.cross(toward);
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for p in points {
            let q = DVec2::new(p.dot(right), p.dot(screen_up));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        if !lo.is_finite() || !hi.is_finite() {
            (lo, hi) = (DVec2::splat(-1.0), DVec2::splat(1.0));
        }
        let extent = (hi - lo).max_element().max(1e-9);
        let half_size = size as f64 / 2.0;
        Camera {
            right,
            up: screen_up,
            toward,
            scale: size as f64 * (1.0 - 2.0 * margin) / extent,
            centre: (lo + hi) / 2.0,
            half_size,
            shift: DVec2::ZERO,
        }
    }

    /// The same view shrunk by `factor` and moved by `shift` pixels: room for an inset.
    pub fn reframed(mut self, factor: f64, shift: DVec2) -> Camera {
        self.scale *= factor;
        self.shift += shift;
        self
    }

    /// Pixel position (x right, y down) and depth (larger is nearer) of a world point.
    pub fn project(&self, p: DVec3) -> DVec3 {
        DVec3::new(
            self.half_size + self.shift.x + (p.dot(self.right) - self.centre.x) * self.scale,
            self.half_size + self.shift.y - (p.dot(self.up) - self.centre.y) * self.scale,
            p.dot(self.toward),
        )
    }

    /// Brightness of a face with unit normal `n`: light from above-left of the viewer.
    fn shade(&self, n: DVec3) -> f32 {
        let light = (self.toward + self.up * 0.7 - self.right * 0.4).normalize();
        (0.35 + 0.65 * n.dot(light).max(0.0)) as f32
    }
}

/// A picture being drawn: colour (a tiny-skia pixmap) plus a depth buffer.
pub struct Canvas {
    pixmap: Pixmap,
    depth: Vec<f32>,
}

impl Canvas {
    /// A blank square canvas of `size` pixels on a white background.
    pub fn new(size: u32) -> Canvas {
        let size = size.max(1);
        let mut pixmap = Pixmap::new(size, size).expect("a square of at least one pixel");
        pixmap.fill(Color::WHITE);
        Canvas {
            pixmap,
            depth: vec![f32::NEG_INFINITY; (size * size) as usize],
        }
    }

    /// Draws the front faces of a closed mesh, each in `colour(face)`, shaded.
    pub fn draw_mesh(&mut self, camera: &Camera, mesh: &Mesh, colour: impl Fn(usize) -> Rgb) {
        let projected: Vec<DVec3> = mesh.vertices().iter().map(|&p| camera.project(p)).collect();
        for (f, face) in mesh.faces().iter().enumerate() {
            let c = mesh.face_cross(f);
            // A closed mesh hides its back faces behind its front ones.
            if c.dot(camera.toward) <= 0.0 {
                continue;
            }
            let shade = camera.shade(c.normalize());
            let rgb = colour(f).map(|v| (v as f32 * shade).round().min(255.0) as u8);
            self.fill_triangle(face.map(|i| projected[i as usize]), rgb, 1.0);
        }
    }

    /// Draws a flat polygon (a cut plane) see-through, behind what is already nearer.
    pub fn draw_glass(&mut self, camera: &Camera, polygon: &[DVec3], rgb: Rgb, alpha: f32) {
        let p: Vec<DVec3> = polygon.iter().map(|&q| camera.project(q)).collect();
        for i in 1..p.len().saturating_sub(1) {
            self.fill_triangle([p[0], p[i], p[i + 1]], rgb, alpha);
        }
    }

    /// Rasterises one projected triangle at pixel centres with a depth test. Opaque
    /// triangles (`alpha` = 1) write depth; see-through ones blend and do not.
    fn fill_triangle(&mut self, [a, b, c]: [DVec3; 3], rgb: Rgb, alpha: f32) {
        let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
        if area.abs() < 1e-12 {
            return;
        }
        let w = self.pixmap.width() as i64;
        let h = self.pixmap.height() as i64;
        let x0 = (a.x.min(b.x).min(c.x).floor() as i64).max(0);
        let x1 = (a.x.max(b.x).max(c.x).ceil() as i64).min(w - 1);
        let y0 = (a.y.min(b.y).min(c.y).floor() as i64).max(0);
        let y1 = (a.y.max(b.y).max(c.y).ceil() as i64).min(h - 1);
        let edge =
            |p: DVec3, q: DVec3, x: f64, y: f64| (q.x - p.x) * (y - p.y) - (q.y - p.y) * (x - p.x);
        let data = self.pixmap.data_mut();
        for y in y0..=y1 {
            let py = y as f64 + 0.5;
            for x in x0..=x1 {
                let px = x as f64 + 0.5;
                // Barycentric weights, all ≥ 0 inside whichever way the triangle winds;
                // each tested as soon as it is known, since most pixels of a thin
                // triangle's box fail the first.
                let wa = edge(b, c, px, py) / area;
                if wa < 0.0 {
                    continue;
                }
                let wb = edge(c, a, px, py) / area;
                if wb < 0.0 {
                    continue;
                }
                let wc = 1.0 - wa - wb;
                if wc < 0.0 {
                    continue;
                }
                let z = (wa * a.z + wb * b.z + wc * c.z) as f32;
                let i = (y * w + x) as usize;
                if z <= self.depth[i] {
                    continue;
                }
                let px = &mut data[4 * i..4 * i + 4];
                if alpha >= 1.0 {
                    self.depth[i] = z;
                    px[..3].copy_from_slice(&rgb);
                } else {
                    for k in 0..3 {
                        px[k] =
                            (rgb[k] as f32 * alpha + px[k] as f32 * (1.0 - alpha)).round() as u8;
                    }
                }
                px[3] = 255;
            }
        }
    }

    /// Strokes a closed or open polyline of world points (no depth test: for outlines
    /// drawn before the meshes, or over everything).
    pub fn draw_lines(
        &mut self,
        camera: &Camera,
        points: &[DVec3],
        closed: bool,
        rgb: Rgb,
        width: f32,
    ) {
        let mut path = PathBuilder::new();
        for (i, &p) in points.iter().enumerate() {
            let q = camera.project(p);
            if i == 0 {
                path.move_to(q.x as f32, q.y as f32);
            } else {
                path.line_to(q.x as f32, q.y as f32);
            }
        }
        if closed {
            path.close();
        }
        if let Some(path) = path.finish() {
            let stroke = Stroke {
                width,
                ..Stroke::default()
            };
            self.pixmap
                .stroke_path(&path, &paint(rgb), &stroke, Transform::identity(), None);
        }
    }

    /// Fills a polygon of world points (no depth test).
    pub fn fill_polygon(&mut self, camera: &Camera, points: &[DVec3], rgb: Rgb) {
        let px: Vec<DVec2> = points
            .iter()
            .map(|&p| camera.project(p).truncate())
            .collect();
        self.fill_pixels(&[px], rgb);
    }

    /// Draws `text` (digits) in a white disc centred at pixel `at`, `height` pixels high.
    pub fn draw_number(&mut self, at: DVec2, text: &str, height: f64) {
        let width = crate::label::glyph::text_width(text) * height;
        let radius = (width.max(height) * 0.5 + height * 0.35) as f32;
        if let Some(disc) = PathBuilder::from_circle(at.x as f32, at.y as f32, radius) {
            self.pixmap.fill_path(
                &disc,
                &paint([255, 255, 255]),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
            let stroke = Stroke {
                width: (height * 0.08).max(1.0) as f32,
                ..Stroke::default()
            };
            self.pixmap.stroke_path(
                &disc,
                &paint([40, 40, 40]),
                &stroke,
                Transform::identity(),
                None,
            );
        }
        // Glyphs are y-up with the origin at the bottom-left; pixels are y-down.
        let origin = at + DVec2::new(-width / 2.0, height / 2.0);
        let polygons: Vec<Vec<DVec2>> = crate::label::glyph::outline(text)
            .into_iter()
            .map(|poly| {
                poly.into_iter()
                    .map(|q| origin + DVec2::new(q.x, -q.y) * height)
                    .collect()
            })
            .collect();
        self.fill_pixels(&polygons, [30, 30, 30]);
    }

    fn fill_pixels(&mut self, polygons: &[Vec<DVec2>], rgb: Rgb) {
        let mut path = PathBuilder::new();
        for poly in polygons {
            for (i, q) in poly.iter().enumerate() {
                if i == 0 {
                    path.move_to(q.x as f32, q.y as f32);
                } else {
                    path.line_to(q.x as f32, q.y as f32);
                }
            }
            path.close();
        }
        if let Some(path) = path.finish() {
            self.pixmap.fill_path(
                &path,
                &paint(rgb),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }

    /// Puts a smaller picture into this one with its top-left corner at pixel `at`,
    /// framed.
    pub fn draw_inset(&mut self, inset: &Canvas, at: (i32, i32)) {
        self.pixmap.draw_pixmap(
            at.0,
            at.1,
            inset.pixmap.as_ref(),
            &tiny_skia::PixmapPaint::default(),
            Transform::identity(),
            None,
        );
        let (w, h) = (inset.pixmap.width() as f32, inset.pixmap.height() as f32);
        if let Some(frame) = tiny_skia::Rect::from_xywh(at.0 as f32, at.1 as f32, w, h) {
            let path = PathBuilder::from_rect(frame);
            let stroke = Stroke {
                width: 2.0,
                ..Stroke::default()
            };
            self.pixmap.stroke_path(
                &path,
                &paint([120, 120, 120]),
                &stroke,
                Transform::identity(),
                None,
            );
        }
    }

    /// The picture as PNG bytes.
    ///
    /// Compressed in png's fast mode rather than tiny-skia's default: on the full
    /// bunny's pictures deflate was most of the drawing time, and a few more kilobytes
    /// of PNG cost nobody anything.
    pub fn encode_png(&self) -> Result<Vec<u8>, String> {
        let rgba = self.pixmap.clone().take_demultiplied();
        let mut data = Vec::new();
        let mut encoder = png::Encoder::new(&mut data, self.pixmap.width(), self.pixmap.height());
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::Fast);
        let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
        writer.write_image_data(&rgba).map_err(|e| e.to_string())?;
        writer.finish().map_err(|e| e.to_string())?;
        Ok(data)
    }

    /// The colour of one pixel.
    #[cfg(test)]
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        self.pixmap.pixel(x, y).map(|c| {
            let c = c.demultiply();
            [c.red(), c.green(), c.blue()]
        })
    }
}

fn paint(rgb: Rgb) -> Paint<'static> {
    let mut paint = Paint::default();
    paint.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    paint.anti_alias = true;
    paint
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::cuboid;

    /// A 10 mm cube in orange, seen three-quarter on a canvas of `size` pixels.
    fn drawn_cube(size: u32) -> Canvas {
        let cube = cuboid(DVec3::ZERO, DVec3::splat(10.0));
        let camera = Camera::three_quarter(DVec3::Z, cube.vertices().iter().copied(), size, 0.1);
        let mut canvas = Canvas::new(size);
        canvas.draw_mesh(&camera, &cube, |_| [200, 100, 50]);
        canvas
    }

    #[test]
    fn a_cube_fills_the_middle_and_leaves_the_corners_white() {
        let canvas = drawn_cube(200);
        assert_eq!(canvas.pixel(2, 2), Some([255, 255, 255]));
        let middle = canvas.pixel(100, 100).unwrap();
        assert_ne!(middle, [255, 255, 255]);
        // Shaded: darker than or as bright as the base colour, same hue ordering.
        assert!(middle[0] <= 200 && middle[0] > middle[1] && middle[1] > middle[2]);
    }

    #[test]
    fn digits_leave_ink_where_they_are_drawn_and_nowhere_else() {
        let mut canvas = Canvas::new(400);
        canvas.draw_number(DVec2::new(200.0, 200.0), "0123456789", 30.0);
        canvas.draw_number(DVec2::new(100.0, 100.0), "12", 80.0);
        let inked = |x0: u32, y0: u32, x1: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let p = canvas.pixmap.pixel(x, y).unwrap();
                    (p.red(), p.green(), p.blue()) != (255, 255, 255)
                })
                .count()
        };
        assert!(inked(60, 60, 140, 140) > 100, "the large 12 is drawn");
        assert!(
            inked(100, 185, 300, 215) > 100,
            "the row of digits is drawn"
        );
        assert_eq!(inked(0, 300, 100, 400), 0, "nothing far from the numbers");
        assert!(canvas.encode_png().is_ok());
    }

    #[test]
    fn the_png_decodes_to_the_pixels_drawn() {
        let canvas = drawn_cube(120);
        let bytes = canvas.encode_png().unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut rgba = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut rgba).unwrap();
        assert_eq!((info.width, info.height), (120, 120));
        assert_eq!(info.color_type, png::ColorType::Rgba);
        for (x, y) in [(2, 2), (60, 60), (30, 90), (90, 30)] {
            let i = 4 * (y * 120 + x) as usize;
            let want = canvas.pixel(x, y).unwrap();
            assert_eq!(&rgba[i..i + 3], &want[..], "pixel ({x}, {y})");
        }
    }

    #[test]
    fn the_nearer_of_two_cubes_hides_the_farther() {
        let far = cuboid(DVec3::ZERO, DVec3::splat(10.0));
        let camera = Camera::three_quarter(DVec3::Z, far.vertices().iter().copied(), 100, 0.1);
        // The same cube, moved toward the viewer: it covers the centre.
        let mut near = far.clone();
        near.translate(camera.toward * 5.0);
        for order in [[&far, &near], [&near, &far]] {
            let mut canvas = Canvas::new(100);
            canvas.draw_mesh(&camera, order[0], |_| {
                if std::ptr::eq(order[0], &near) {
                    [0, 0, 255]
                } else {
                    [255, 0, 0]
                }
            });
            canvas.draw_mesh(&camera, order[1], |_| {
                if std::ptr::eq(order[1], &near) {
                    [0, 0, 255]
                } else {
                    [255, 0, 0]
                }
            });
            let c = canvas.pixel(50, 50).unwrap();
            assert!(c[2] > 0 && c[0] == 0, "{c:?}");
        }
    }
}
