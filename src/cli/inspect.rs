//! `cleave inspect`: what a model is and how well it prints as it is.

use std::path::PathBuf;

use clap::Args;
use cleave::input::Format;
use cleave::mesh::{StlFormat, into_solid, topology};
use cleave::printability::{best_pose, overhang_area};
use glam::DVec3;
use serde_json::json;

use super::{PrintArgs, print_json, round};

/// Arguments of `cleave inspect`.
#[derive(Args)]
pub(crate) struct InspectArgs {
    /// The model file (STL, OBJ or 3MF).
    model: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    print: PrintArgs,
}

pub(crate) fn run(args: InspectArgs) -> anyhow::Result<()> {
    let opts = args.print.pose_options();
    let file = super::read_surface_file(&args.model)?;
    let topo = topology(&file.mesh);
    let volume = file.mesh.signed_volume();
    let area = file.mesh.area();
    let bbox = file.mesh.aabb();
    // What repair would do, for a surface that is not a closed, oriented solid.
    let repair = (!(topo.is_closed() && topo.is_oriented()))
        .then(|| cleave::mesh::repair(&file.mesh).map(|(m, r)| (into_solid(m), r)));
    // Overhang and pose need outward normals: use the solid when there is one (the
    // repaired one, as a job would cut).
    let solid = match &repair {
        Some(Ok((Ok(m), _))) => Ok(m.clone()),
        _ => into_solid(file.mesh.clone()),
    };
    let measured = solid.as_ref().unwrap_or(&file.mesh);
    let overhang = overhang_area(measured, DVec3::Z, &opts.overhang);
    let pose = match &solid {
        Ok(m) => Some(best_pose(m, &opts)?),
        Err(_) => None,
    };

    let closed = topo.is_closed();
    let oriented = topo.is_oriented();
    if args.json {
        let size = bbox.map(|b| b.size().to_array()).unwrap_or_default();
        return print_json(&json!({
            "file": args.model.display().to_string(),
            "format": match file.format {
                Format::Stl(StlFormat::Binary) => "binary",
                Format::Stl(StlFormat::Ascii) => "ascii",
                Format::Obj => "obj",
                Format::ThreeMf => "3mf",
            },
            "triangles": file.mesh.face_count(),
            "vertices": file.mesh.vertices().len(),
            "degenerate_dropped": file.degenerate_dropped,
            "closed": closed,
            "oriented": oriented,
            "boundary_edges": topo.boundary_edges,
            "nonmanifold_edges": topo.nonmanifold_edges,
            "misoriented_edges": topo.misoriented_edges,
            "inside_out": closed && oriented && volume < 0.0,
            "size_mm": size.map(|x| round(x, 4)),
            "area_mm2": round(area, 4),
            "volume_mm3": round(volume, 4),
            "overhang_mm2": round(overhang, 4),
            "repair": match &repair {
                None => serde_json::Value::Null,
                Some(Ok((Ok(m), r))) => {
                    // The record's keys (`source.repair`), with the repaired volume.
                    let mut v = serde_json::to_value(cleave::mesh::RepairReport {
                        filled_area_mm2: round(r.filled_area_mm2, 4),
                        ..*r
                    })?;
                    v["volume_mm3"] = json!(round(m.signed_volume(), 4));
                    v
                }
                Some(Ok((Err(why), _))) => json!({ "error": why.to_string() }),
                Some(Err(why)) => json!({ "error": why.to_string() }),
            },
            "best_pose": pose.map(|p| json!({
                "up": p.up.to_array().map(|x| round(x, 6)),
                "overhang_mm2": round(p.overhang_mm2, 4),
                "contact_area_mm2": round(p.contact_area_mm2, 4),
                "stable": p.stable,
            })),
        }));
    }

    let yes = |b: bool| if b { "yes" } else { "no" };
    println!("{}  ({})", args.model.display(), file.format.name());
    println!("  triangles   {}", file.mesh.face_count());
    println!("  vertices    {}", file.mesh.vertices().len());
    if file.degenerate_dropped > 0 {
        println!("  dropped     {} degenerate faces", file.degenerate_dropped);
    }
    println!(
        "  closed      {}{}",
        yes(closed),
        if closed {
            String::new()
        } else {
            format!(
                " ({} open, {} non-manifold edges)",
                topo.boundary_edges, topo.nonmanifold_edges
            )
        }
    );
    println!("  oriented    {}", yes(oriented));
    if let Some(b) = bbox {
        let s = b.size();
        println!("  size        {:.1} × {:.1} × {:.1} mm", s.x, s.y, s.z);
    }
    println!("  area        {area:.1} mm²");
    println!(
        "  volume      {volume:.1} mm³{}",
        if volume < 0.0 && closed {
            " (inside out)"
        } else {
            ""
        }
    );
    match &repair {
        None => {}
        Some(Ok((Ok(m), r))) => println!(
            "  repair      {} holes closed ({:.1} mm²), {} faces removed, {} corners welded, \
             {} faces turned; {} shell{}, {:.1} mm³",
            r.holes_filled,
            r.filled_area_mm2,
            r.faces_removed,
            r.vertices_welded,
            r.flipped,
            r.shells,
            if r.shells == 1 { "" } else { "s" },
            m.signed_volume()
        ),
        Some(Ok((Err(why), _))) => println!("  repair      cannot make it a solid: {why}"),
        Some(Err(why)) => println!("  repair      cannot: {why}"),
    }
    println!("  overhang    {overhang:.1} mm² as stored (+Z up)");
    match (pose, solid) {
        (Some(p), _) => println!(
            "  best pose   up ({:.3}, {:.3}, {:.3}): overhang {:.1} mm², on the bed {:.1} mm²{}",
            p.up.x,
            p.up.y,
            p.up.z,
            p.overhang_mm2,
            p.contact_area_mm2,
            if p.stable {
                ""
            } else {
                " (balanced on an edge)"
            }
        ),
        (None, Err(why)) => println!("  best pose   none: {why}"),
        (None, Ok(_)) => {}
    }
    Ok(())
}
