//! The watched-folder daemon: files dropped into `inbox/` come out as results in
//! `outbox/`, crash-safe.
//!
//! Every step of a job is an atomic rename on one filesystem, so a crash at any point
//! loses nothing: on restart each job left in `work/` is finished or redone.

pub mod claim;
pub mod farm;
pub mod folders;
pub mod inbox;
pub mod job;
pub mod lock;
pub mod metrics;
pub mod printq;
pub mod service;
pub mod shared;
pub mod status;
pub mod web;
