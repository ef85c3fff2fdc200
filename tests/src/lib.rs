//! A method defined outside the library crates, as a researcher would add their own: one
//! file implementing [`grasper::method::Method`], registered with one line (see
//! `src/bin/ggbench_plugin.rs`). The end-to-end tests in `tests/` drive the `bench` program
//! (`ggbench`, built here) and the program with this method (`ggbench-plugin`).

use grasper::error::Result;
use grasper::method::{EvalInputs, Method, PerView, TableId, ViewQueries};
use grasper::query::RelevanceMap;

/// `largest-sam-mask`: relevance 1 inside the largest SAM mask of the evaluated view, 0
/// elsewhere, whatever the text (a deliberately trivial per-view method).
#[derive(Clone, Copy, Debug, Default)]
pub struct LargestSamMask;

impl Method for LargestSamMask {
    fn id(&self) -> &str {
        "largest-sam-mask"
    }

    fn description(&self) -> &str {
        "test plug-in: relevance 1 inside the view's largest SAM mask, whatever the text"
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
        let seg = &inputs.view_2d(self.id(), view)?.features.segmentation;
        let mut area = vec![0usize; seg.masks.len()];
        for &m in &seg.mask_of_pixel {
            if let Some(a) = usize::try_from(m).ok().and_then(|m| area.get_mut(m)) {
                *a += 1;
            }
        }
        let largest = (0..area.len()).max_by_key(|&m| (area[m], std::cmp::Reverse(m)));
        let relevance: Vec<f32> = seg
            .mask_of_pixel
            .iter()
            .map(|&m| {
                f32::from(u8::from(
                    largest.is_some_and(|l| usize::try_from(m) == Ok(l)),
                ))
            })
            .collect();
        let (width, height) = (seg.width, seg.height);
        Ok(Box::new(PerView::new(
            inputs,
            self.id(),
            view,
            move |_q| RelevanceMap {
                width,
                height,
                relevance: relevance.clone(),
                scale_index: None,
            },
        )?))
    }
}
