//! `cleave cut`: one plane cut, every piece written out.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use cleave::mesh::{FaceOrigin, Plane, check_closed, snap_tolerance, split_pieces, write_stl};
use glam::DVec3;
use serde_json::json;

use super::{load_solid, parse_vec3, print_json, round};

/// Arguments of `cleave cut`.
#[derive(Args)]
pub(crate) struct CutArgs {
    /// The STL file (binary or ASCII); must be a closed solid.
    model: PathBuf,
    /// A point on the cutting plane, in the model's coordinates (mm).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    point: [f64; 3],
    /// The plane's normal; pieces on its side are numbered after the others.
    #[arg(long, value_name = "A,B,C", value_parser = parse_vec3, allow_hyphen_values = true)]
    normal: [f64; 3],
    /// Folder for the pieces (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace piece files that already exist.
    #[arg(long)]
    force: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: CutArgs) -> anyhow::Result<()> {
    let plane = Plane::new(DVec3::from(args.point), DVec3::from(args.normal))
        .context("--normal must not be the zero vector")?;
    let model = load_solid(&args.model)?;
    let pieces = split_pieces(&model.mesh, &plane, 0, snap_tolerance(&model.mesh))
        .with_context(|| format!("{}", model.path.display()))?;
    let stem = model
        .path
        .file_stem()
        .map_or_else(|| "piece".into(), |s| s.to_string_lossy().into_owned());
    let sides = pieces
        .negative
        .iter()
        .map(|m| ("negative", m))
        .chain(pieces.positive.iter().map(|m| ("positive", m)));
    let planned: Vec<_> = sides
        .enumerate()
        .map(|(i, (side, mesh))| {
            (
                args.out.join(format!("{stem}-{:02}.stl", i + 1)),
                side,
                mesh,
            )
        })
        .collect();
    // Check every target before writing any, so a refusal leaves nothing half done.
    if !args.force
        && let Some((path, ..)) = planned.iter().find(|(p, ..)| p.exists())
    {
        anyhow::bail!(
            "{} already exists (pass --force to replace it)",
            path.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;

    let mut report = Vec::new();
    for (path, side, mesh) in &planned {
        write_stl(path, mesh).with_context(|| format!("cannot write {}", path.display()))?;
        let cap_mm2 = mesh.area_where(|o| o == FaceOrigin::Cap(0));
        report.push(json!({
            "file": path.display().to_string(),
            "side": side,
            "triangles": mesh.face_count(),
            "volume_mm3": round(mesh.signed_volume(), 4),
            "cut_face_mm2": round(cap_mm2, 4),
            "closed": check_closed(mesh).is_ok(),
        }));
    }
    if args.json {
        return print_json(&json!({ "pieces": report }));
    }
    if planned.len() == 1 {
        println!("the plane does not cut the model; wrote it whole");
    }
    for r in &report {
        println!(
            "{}  {} triangles, {:.1} mm³, {} side{}",
            r["file"].as_str().unwrap_or_default(),
            r["triangles"],
            r["volume_mm3"].as_f64().unwrap_or_default(),
            r["side"].as_str().unwrap_or_default(),
            if r["closed"].as_bool() == Some(true) {
                ""
            } else {
                " (NOT closed)"
            },
        );
    }
    Ok(())
}
