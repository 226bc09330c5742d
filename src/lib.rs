//! cleave cuts a triangle mesh that would need support material into pieces that each
//! print without it in their own best orientation.
//!
//! Data flows one way:
//!
//! ```text
//! STL ─▶ mesh (load, weld, validate) ─▶ simplify ─▶ search ─▶ cut full mesh
//!     ─▶ orient + place each piece ─▶ outputs
//! ```
//!
//! [`mesh`] owns geometry and topology; [`printability`] owns overhang and print poses.

pub mod atomic;
pub mod connectors;
pub mod daemon;
pub mod decompose;
pub mod input;
pub mod label;
pub mod mesh;
pub mod names;
pub mod pipeline;
pub mod printability;
pub mod printer;
pub mod printhost;
pub mod queue;
pub mod report;
pub mod search;
pub mod settings;
pub mod slicer;

#[cfg(test)]
pub(crate) mod test_meshes;
