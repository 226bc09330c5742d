//! `cleave orient`: the model in its best print pose.

use std::path::PathBuf;

use clap::Args;
use cleave::mesh::write_stl;
use cleave::printability::{best_pose, place_on_bed};
use serde_json::json;

use super::{PrintArgs, load_solid, print_json, round};
use anyhow::Context;

/// Arguments of `cleave orient`.
#[derive(Args)]
pub(crate) struct OrientArgs {
    /// The STL file (binary or ASCII); must be a closed solid.
    model: PathBuf,
    /// Where to write the oriented model (binary STL).
    #[arg(short, long, value_name = "OUT.stl")]
    output: PathBuf,
    /// Replace OUT.stl if it exists.
    #[arg(long)]
    force: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    print: PrintArgs,
}

pub(crate) fn run(args: OrientArgs) -> anyhow::Result<()> {
    let opts = args.print.pose_options();
    if args.output.exists() && !args.force {
        anyhow::bail!(
            "{} already exists (pass --force to replace it)",
            args.output.display()
        );
    }
    let model = load_solid(&args.model)?;
    let pose =
        best_pose(&model.mesh, &opts).with_context(|| format!("{}", model.path.display()))?;
    let (rotation, translation) = place_on_bed(&model.mesh, &pose);
    let mut placed = model.mesh;
    placed.transform(rotation, translation);
    write_stl(&args.output, &placed)
        .with_context(|| format!("cannot write {}", args.output.display()))?;

    // Row-major, as people and numpy read matrices.
    let rows = [rotation.row(0), rotation.row(1), rotation.row(2)];
    if args.json {
        return print_json(&json!({
            "up": pose.up.to_array().map(|x| round(x, 9)),
            "rotation": rows.map(|r| r.to_array().map(|x| round(x, 9))),
            "translation": translation.to_array().map(|x| round(x, 6)),
            "overhang_mm2": round(pose.overhang_mm2, 4),
            "contact_area_mm2": round(pose.contact_area_mm2, 4),
            "stable": pose.stable,
            "output": args.output.display().to_string(),
        }));
    }
    println!(
        "up ({:.4}, {:.4}, {:.4}): overhang {:.1} mm², on the bed {:.1} mm²",
        pose.up.x, pose.up.y, pose.up.z, pose.overhang_mm2, pose.contact_area_mm2
    );
    println!("rotation");
    for r in rows {
        println!("  [{:9.6} {:9.6} {:9.6}]", r.x, r.y, r.z);
    }
    println!("wrote {}", args.output.display());
    Ok(())
}
