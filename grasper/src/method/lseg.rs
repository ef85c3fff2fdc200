//! `lseg` (Table I): LSeg-like dense per-view features of the evaluated view itself, no 3D
//! field; relevance from the per-pixel features (LERF's formula), the 3D box from the mask
//! back-projected with the measured depth.

use super::{EvalInputs, Method, PerView, TableId, ViewQueries};
use crate::baselines::lseg_relevance;
use crate::error::Result;

/// The `lseg` method.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Lseg;

impl Method for Lseg {
    fn id(&self) -> &str {
        "lseg"
    }

    fn description(&self) -> &str {
        "LSeg on the evaluated view itself (no 3D field): simulated LSeg-like dense features \
         on 4 px cells, per-pixel relevance; accuracy at the deepest pixel of a tied maximum"
    }

    fn tables(&self) -> Vec<TableId> {
        vec![TableId::Table1]
    }

    fn reads_eval_2d(&self) -> bool {
        true
    }

    fn prepare_view<'a>(
        &'a self,
        inputs: &EvalInputs<'a>,
        view: usize,
        _downsample: u32,
    ) -> Result<Box<dyn ViewQueries + 'a>> {
        let dense = &inputs.view_2d(self.id(), view)?.dense;
        let (canonical, temperature) = (inputs.canonical, inputs.config.query.temperature);
        Ok(Box::new(PerView::new(inputs, self.id(), view, move |q| {
            lseg_relevance(dense, q, canonical, temperature)
        })?))
    }

    /// The bytes of every eval view's dense features.
    fn memory_bytes(&self, inputs: &EvalInputs<'_>) -> usize {
        inputs.eval_2d.iter().map(|o| o.dense.memory_bytes()).sum()
    }
}
