//! `lerf+grasp` (Table II): the LERF-style field's >= 0.85 mask on every scan view,
//! back-projected with its rendered depth and normals, then the same proposal generator as
//! every method, tried in score order.

use super::{GraspInputs, Method, MethodContext, TableId, field_cloud};
use crate::clouds::ObjectCloud;
use crate::error::Result;
use crate::features::FeatureVariant;
use crate::query::TextQuery;

/// The `lerf+grasp` method.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LerfGrasp;

impl Method for LerfGrasp {
    fn id(&self) -> &str {
        "lerf+grasp"
    }

    fn description(&self) -> &str {
        "LERF* + grasps: the lerf field's >= 0.85 mask on the scan views back-projected with \
         rendered depth, then our AnyGrasp stand-in in score order (the paper feeds AnyGrasp)"
    }

    fn tables(&self) -> Vec<TableId> {
        vec![TableId::Table2]
    }

    fn trains(&self, _ctx: &MethodContext<'_>) -> Option<FeatureVariant> {
        Some(FeatureVariant::Lerf)
    }

    fn object_cloud(&self, inputs: &GraspInputs<'_>, q: &TextQuery) -> Result<Option<ObjectCloud>> {
        field_cloud(inputs, self.id(), q).map(Some)
    }
}
