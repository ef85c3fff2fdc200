//! The LERF-style field (LERF*): CLIP features of square patches at 7 scales distilled per
//! pixel into a scale-conditioned decoder on the capture's shared geometry (real LERF trains
//! its own NeRF), no masks, no contrastive loss; queries pick the best scale (LERF's
//! relevance). `lerf` is its Table I row, `lerf-full` its Table III full rebuild. Its grasping
//! row is [`super::lerf_grasp`].

use super::{Method, MethodContext, TableId, UpdateRole};
use crate::features::FeatureVariant;

/// One configuration of the LERF-style field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lerf {
    id: &'static str,
    description: &'static str,
    tables: &'static [TableId],
    role: Option<UpdateRole>,
}

impl Lerf {
    /// `lerf` (Table I).
    pub fn table1() -> Self {
        Self {
            id: "lerf",
            description: "LERF* (LERF with depth supervision): multi-scale CLIP crop pyramid \
                          distilled per pixel with metric-scale conditioning, 30-scale search \
                          at query time; on our Gaussian geometry instead of a NeRF, no DINO \
                          head",
            tables: &[TableId::Table1],
            role: None,
        }
    }

    /// `lerf-full` (Table III): the LERF-style field retrained on the new scene's 16 views.
    pub fn full_rebuild() -> Self {
        Self {
            id: "lerf-full",
            description: "LERF* full retrain from the new scene's 16 views (geometry and \
                          language field; LERF has no update step)",
            tables: &[TableId::Table3],
            role: Some(UpdateRole::FullRebuild),
        }
    }
}

impl Method for Lerf {
    fn id(&self) -> &str {
        self.id
    }

    fn description(&self) -> &str {
        self.description
    }

    fn tables(&self) -> Vec<TableId> {
        self.tables.to_vec()
    }

    fn trains(&self, _ctx: &MethodContext<'_>) -> Option<FeatureVariant> {
        Some(FeatureVariant::Lerf)
    }

    fn update_role(&self) -> Option<UpdateRole> {
        self.role
    }
}
