//! Writing a 3MF package: one mesh object per placed mesh, each with a build item.

use std::io::{self, Seek, Write};

use glam::{DMat3, DVec3};
use zip::ZipWriter;
use zip::write::SimpleFileOptions;

use super::{CORE_NS, MODEL_REL_TYPE};
use crate::mesh::Mesh;

/// A mesh to write, and where the build places it: `rotation · v + translation`.
#[derive(Clone, Copy, Debug)]
pub struct Placed<'a> {
    /// The object's name, as slicers list it.
    pub name: &'a str,
    /// The mesh, in its own coordinates (mm).
    pub mesh: &'a Mesh,
    /// The linear part of its placement.
    pub rotation: DMat3,
    /// Where its origin goes (mm).
    pub translation: DVec3,
}

/// Writes a 3MF package holding `objects`, each its own object and build item.
pub fn write_3mf<W: Write + Seek>(w: W, objects: &[Placed<'_>]) -> io::Result<()> {
    let mut zip = ZipWriter::new(w);
    // The fastest level: the full bunny's package (70 k triangles) took 0.33 s longer
    // at the default level, a twentieth of the whole job, for a file a sixth smaller.
    let deflated = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .compression_level(Some(1))
        .unix_permissions(0o644);
    zip.start_file("[Content_Types].xml", deflated)
        .map_err(io::Error::other)?;
    zip.write_all(
        b"<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
          <Types xmlns=\"http://schemas.openxmlformats.org/package/2006/content-types\">\
          <Default Extension=\"rels\" \
          ContentType=\"application/vnd.openxmlformats-package.relationships+xml\"/>\
          <Default Extension=\"model\" \
          ContentType=\"application/vnd.ms-package.3dmanufacturing-3dmodel+xml\"/>\
          </Types>\n",
    )?;
    zip.start_file("_rels/.rels", deflated)
        .map_err(io::Error::other)?;
    write!(
        zip,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <Relationships xmlns=\"http://schemas.openxmlformats.org/package/2006/relationships\">\
         <Relationship Target=\"/3D/3dmodel.model\" Id=\"rel0\" Type=\"{MODEL_REL_TYPE}\"/>\
         </Relationships>\n"
    )?;
    zip.start_file("3D/3dmodel.model", deflated)
        .map_err(io::Error::other)?;
    {
        let mut out = io::BufWriter::with_capacity(1 << 16, &mut zip);
        write_model(&mut out, objects)?;
        out.flush()?;
    }
    zip.finish().map_err(io::Error::other)?;
    Ok(())
}

fn write_model(out: &mut impl Write, objects: &[Placed<'_>]) -> io::Result<()> {
    writeln!(out, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>")?;
    writeln!(
        out,
        "<model unit=\"millimeter\" xml:lang=\"en-US\" xmlns=\"{CORE_NS}\">"
    )?;
    writeln!(out, " <metadata name=\"Application\">cleave</metadata>")?;
    writeln!(out, " <resources>")?;
    for (k, o) in objects.iter().enumerate() {
        writeln!(
            out,
            "  <object id=\"{}\" type=\"model\" name=\"{}\">",
            k + 1,
            escape(o.name)
        )?;
        writeln!(out, "   <mesh>\n    <vertices>")?;
        // Line by line into a buffer: `write!` took most of the package's time on a
        // large model, in its formatting machinery more than in the numbers.
        let mut line = Vec::with_capacity(128);
        for v in o.mesh.vertices() {
            line.clear();
            for (name, x) in [
                (&b"     <vertex x=\""[..], v.x),
                (b"\" y=\"", v.y),
                (b"\" z=\"", v.z),
            ] {
                line.extend_from_slice(name);
                push_decimal(&mut line, x);
            }
            line.extend_from_slice(b"\"/>\n");
            out.write_all(&line)?;
        }
        writeln!(out, "    </vertices>\n    <triangles>")?;
        let mut digits = itoa::Buffer::new();
        for corners in o.mesh.faces() {
            line.clear();
            for (name, i) in [&b"     <triangle v1=\""[..], b"\" v2=\"", b"\" v3=\""]
                .into_iter()
                .zip(corners)
            {
                line.extend_from_slice(name);
                line.extend_from_slice(digits.format(*i).as_bytes());
            }
            line.extend_from_slice(b"\"/>\n");
            out.write_all(&line)?;
        }
        writeln!(out, "    </triangles>\n   </mesh>\n  </object>")?;
    }
    writeln!(out, " </resources>\n <build>")?;
    for (k, o) in objects.iter().enumerate() {
        let m = o.rotation.to_cols_array();
        let t = o.translation;
        writeln!(
            out,
            "  <item objectid=\"{}\" transform=\"{} {} {} {} {} {} {} {} {} {} {} {}\"/>",
            k + 1,
            m[0],
            m[1],
            m[2],
            m[3],
            m[4],
            m[5],
            m[6],
            m[7],
            m[8],
            t.x,
            t.y,
            t.z
        )?;
    }
    writeln!(out, " </build>\n</model>")
}

/// Appends `x` as `Display` spells it: ryu's digits are the same (the shortest that read
/// back as `x`), and it is several times faster; only its spelling of whole numbers
/// (`3.0`) and its exponents for the very large and small differ, and an exponent is
/// left to `Display`.
pub(super) fn push_decimal(out: &mut Vec<u8>, x: f64) {
    if x.is_finite() {
        let mut buf = ryu::Buffer::new();
        let text = buf.format_finite(x);
        if !text.contains('e') {
            out.extend_from_slice(text.strip_suffix(".0").unwrap_or(text).as_bytes());
            return;
        }
    }
    // Writing to a Vec cannot fail.
    let _ = write!(out, "{x}");
}

/// `text` safe inside an XML attribute.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 => out.push(' '),
            c => out.push(c),
        }
    }
    out
}
