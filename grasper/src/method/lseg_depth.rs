//! `lseg+depth` (Table II): the LSeg-like mask of every scan view back-projected with the
//! measured depth (no normals), then the same proposal generator as every method, tried in
//! score order.

use super::{GraspInputs, Method, TableId};
use crate::clouds::{ObjectCloud, lseg_object_cloud};
use crate::error::{GrasperError, Result};
use crate::query::TextQuery;

/// The `lseg+depth` method.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LsegDepth;

impl Method for LsegDepth {
    fn id(&self) -> &str {
        "lseg+depth"
    }

    fn description(&self) -> &str {
        "LSeg + grasps: every scan view's LSeg >= 0.85 mask back-projected with its measured \
         depth (no normals, no fusion beyond the union and the outlier filter), then our \
         AnyGrasp stand-in in score order"
    }

    fn tables(&self) -> Vec<TableId> {
        vec![TableId::Table2]
    }

    fn object_cloud(&self, inputs: &GraspInputs<'_>, q: &TextQuery) -> Result<Option<ObjectCloud>> {
        if inputs.scan_2d.len() != inputs.scans.len() {
            return Err(GrasperError::InvalidInput {
                input: format!("method {}", self.id()),
                problem: format!(
                    "{} scan views but {} 2D outputs",
                    inputs.scans.len(),
                    inputs.scan_2d.len()
                ),
            });
        }
        let pairs: Vec<_> = inputs
            .scans
            .iter()
            .zip(inputs.scan_2d)
            .map(|(f, o)| (*f, &o.dense))
            .collect();
        Ok(Some(lseg_object_cloud(
            &pairs,
            q,
            inputs.canonical,
            &inputs.config.query,
        )))
    }
}
