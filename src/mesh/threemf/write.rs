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
        for v in o.mesh.vertices() {
            writeln!(
                out,
                "     <vertex x=\"{}\" y=\"{}\" z=\"{}\"/>",
                v.x, v.y, v.z
            )?;
        }
        writeln!(out, "    </vertices>\n    <triangles>")?;
        for [a, b, c] in o.mesh.faces() {
            writeln!(out, "     <triangle v1=\"{a}\" v2=\"{b}\" v3=\"{c}\"/>")?;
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
