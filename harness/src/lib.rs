//! The `bench` harness: command line, registry, presets, the per-scene pipeline with its
//! stage plug-in point, aggregation, reports, resume, shards and merge.
//!
//! The binary (`src/main.rs`) only parses arguments and calls [`cli::run`]; all logic lives
//! in this library so that tests drive it directly.

pub mod argv;
pub mod capture;
pub mod cli;
pub mod compare_cmd;
pub mod config;
pub mod figures;
pub mod grasping;
pub mod lock;
pub mod memory;
pub mod perf;
pub mod presets;
pub mod registry;
pub mod report;
pub mod results;
pub mod run;
pub mod scene_check;
pub mod scenes_cmd;
pub mod stages;
pub mod summary;
pub mod sweep;
pub mod sweep_plan;
pub mod sweep_report;
pub mod table1;
pub mod table2;
pub mod table3;
pub mod validate;
