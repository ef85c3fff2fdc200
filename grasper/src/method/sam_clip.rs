//! `sam-clip` (Table I): the 2D pseudo-labels themselves. Each pixel takes the CLIP embedding
//! of the SAM mask that owns it in the evaluated view; relevance by LERF's formula; the 3D box
//! from the mask back-projected with the measured depth. A minimal per-view method: a model
//! for plug-ins.

use super::{EvalInputs, Method, PerView, TableId, ViewQueries};
use crate::baselines::sam_clip_relevance;
use crate::error::Result;

/// The `sam-clip` method.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SamClip;

impl Method for SamClip {
    fn id(&self) -> &str {
        "sam-clip"
    }

    fn description(&self) -> &str {
        "the 2D pseudo-labels themselves on the evaluated view: SAM masks scored by CLIP \
         (piecewise-constant relevance, 0 outside every mask); accuracy at the deepest pixel \
         of the best mask"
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
        let features = &inputs.view_2d(self.id(), view)?.features;
        let (canonical, temperature) = (inputs.canonical, inputs.config.query.temperature);
        Ok(Box::new(PerView::new(inputs, self.id(), view, move |q| {
            sam_clip_relevance(features, q, canonical, temperature)
        })?))
    }

    /// The bytes of every eval view's mask embeddings and segmentation map.
    fn memory_bytes(&self, inputs: &EvalInputs<'_>) -> usize {
        inputs
            .eval_2d
            .iter()
            .map(|o| {
                4 * (o.features.embeddings.len() * perception::EMBED_DIM
                    + o.features.segmentation.mask_of_pixel.len())
            })
            .sum()
    }
}
