//! Metrics: record types, metric definitions, bootstrap confidence intervals, aggregation
//! into the rows of Tables I-III, markdown rendering beside the paper's numbers, SVG plots
//! and paired regression comparison of two runs.
//!
//! This crate depends on none of the other ggbench crates: the stages of a run produce
//! [`records`], and everything here is a pure function of them.
//!
//! Intervals used by the tables (see [`stats`]): Table I, 95% percentile cluster bootstrap
//! over queries (B = 2000); Table II, 95% percentile bootstrap over trials (B = 2000), with
//! the Wilson score interval alongside.

pub mod agreement;
pub mod compare;
mod error;
pub mod paper;
pub mod plots;
pub mod records;
pub mod render;
pub mod stats;
pub mod tables;

pub use agreement::{
    AgreementRow, Disagreement, agreement_markdown, disagreements_markdown, physics_agreement,
    update_cross_check_markdown,
};
pub use compare::{
    CompareConfig, Comparison, MetricDelta, MinEffects, Mode, RunRecords, Tolerances, Verdict,
    compare,
};
pub use error::MetricsError;
pub use records::{
    FilterUse, Fit, GeometryErrors, MedianMean, MethodCost, QueryRecord, SceneFailure,
    TrainingDiagnostics, TrialRecord, UpdateCrossCheck, UpdateRecord,
};
pub use stats::{BootstrapConfig, Interval};
pub use tables::{Table1Row, Table2Row, Table3Row, Tables};
