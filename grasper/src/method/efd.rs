//! GaussianGrasper's Efficient Feature Distillation (EFD) field: `ours` and its ablation rows,
//! all configurations of one method. The field is a low-dimensional latent per Gaussian with
//! a two-layer decoder to CLIP space, trained on the frozen geometry with the SAM-mask
//! distillation and contrastive losses (`crate::features`); queries use LERF relevance on
//! the decoded features (`crate::query`); the object cloud is the field's >= 0.85 mask on the
//! scan views with rendered depth and normals, and `ours` orders its grasp proposals with the
//! normal-guided filter.

use super::ComponentState;
use super::{GraspInputs, GraspOrdering, Method, MethodContext, TableId, UpdateRole, field_cloud};
use crate::clouds::ObjectCloud;
use crate::error::Result;
use crate::features::FeatureVariant;
use crate::query::TextQuery;

/// Which EFD variant a configuration trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EfdVariant {
    /// The run's `ours` variant (`grasper.ours_variant`, `ours-no-distill-module` under
    /// `--ablate distill-module`).
    Configured,
    /// Always this variant (an ablation row of Table I).
    Fixed(FeatureVariant),
}

/// How a configuration orders its grasp proposals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EfdOrdering {
    /// The normal-guided filter, unless `--ablate normal-filter`.
    NormalFilter,
    /// By score (the `ours-no-normal-filter` row).
    Score,
}

/// One configuration of the EFD method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Efd {
    id: &'static str,
    description: &'static str,
    tables: &'static [TableId],
    variant: EfdVariant,
    ordering: EfdOrdering,
    role: Option<UpdateRole>,
}

impl Efd {
    /// `ours` (Tables I and II).
    pub fn ours() -> Self {
        Self {
            id: "ours",
            description: "GaussianGrasper: 3D Gaussian field with EFD (latents + decoder), \
                          SAM-mask contrastive loss; grasps with the normal-guided filter",
            tables: &[TableId::Table1, TableId::Table2],
            variant: EfdVariant::Configured,
            ordering: EfdOrdering::NormalFilter,
            role: None,
        }
    }

    /// `ours-no-contrastive` (Table I ablation row).
    pub fn no_contrastive() -> Self {
        Self {
            id: "ours-no-contrastive",
            description: "ours without the contrastive loss (ablation row)",
            tables: &[TableId::Table1],
            variant: EfdVariant::Fixed(FeatureVariant::OursNoContrastive),
            ..Self::ours()
        }
    }

    /// `ours-no-distill-module` (Table I ablation row).
    pub fn no_distill_module() -> Self {
        Self {
            id: "ours-no-distill-module",
            description: "ours without the distillation module (ablation row): SAM-mask CLIP \
                          features at full 512-d per Gaussian with the contrastive loss, no \
                          decoder; not the paper's \"w/o EFD\" protocol (see ours-no-efd)",
            tables: &[TableId::Table1],
            variant: EfdVariant::Fixed(FeatureVariant::OursNoDistillModule),
            ..Self::ours()
        }
    }

    /// `ours-no-efd` (Table I): the paper's "w/o EFD" protocol.
    pub fn no_efd() -> Self {
        Self {
            id: "ours-no-efd",
            description: "the paper's \"w/o EFD\" row: 512-d features per Gaussian distilled \
                          from dense per-pixel MaskCLIP-like features (16 px tokens), no SAM \
                          masks, no contrastive loss, no decoder",
            tables: &[TableId::Table1],
            variant: EfdVariant::Fixed(FeatureVariant::OursNoEfd),
            ..Self::ours()
        }
    }

    /// `ours-no-normal-filter` (Table II).
    pub fn no_normal_filter() -> Self {
        Self {
            id: "ours-no-normal-filter",
            description: "ours without the normal-guided force-closure filter",
            tables: &[TableId::Table2],
            ordering: EfdOrdering::Score,
            ..Self::ours()
        }
    }

    /// `ours-full` (Table III): the field rebuilt from the new scene's 16 views.
    pub fn full_rebuild() -> Self {
        Self {
            id: "ours-full",
            description: "ours, full reconstruction of the new scene from 16 views",
            tables: &[TableId::Table3],
            role: Some(UpdateRole::FullRebuild),
            ..Self::ours()
        }
    }

    /// `ours-update` (Table III): the old field moved and fine-tuned on 5 views.
    pub fn update() -> Self {
        Self {
            id: "ours-update",
            description: "ours, update: move the object's Gaussians, fine-tune on 5 views",
            tables: &[TableId::Table3],
            role: Some(UpdateRole::Update),
            ..Self::ours()
        }
    }
}

impl Method for Efd {
    fn id(&self) -> &str {
        self.id
    }

    fn description(&self) -> &str {
        self.description
    }

    fn tables(&self) -> Vec<TableId> {
        self.tables.to_vec()
    }

    fn trains(&self, ctx: &MethodContext<'_>) -> Option<FeatureVariant> {
        Some(match self.variant {
            EfdVariant::Configured => ctx.config.ours_variant,
            EfdVariant::Fixed(v) => v,
        })
    }

    fn object_cloud(&self, inputs: &GraspInputs<'_>, q: &TextQuery) -> Result<Option<ObjectCloud>> {
        field_cloud(inputs, self.id, q).map(Some)
    }

    fn grasp_ordering(&self, ctx: &MethodContext<'_>) -> GraspOrdering {
        match (self.ordering, ctx.normal_filter) {
            (EfdOrdering::NormalFilter, ComponentState::Enabled) => GraspOrdering::NormalFilter,
            _ => GraspOrdering::Score,
        }
    }

    fn update_role(&self) -> Option<UpdateRole> {
        self.role
    }
}
