//! The one registry of methods, ablations and presets: `bench list` prints it, and every
//! name on the command line or in a config file is checked against it.

use serde::{Deserialize, Serialize};

/// One of the paper's result tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum TableId {
    /// Table I: open-vocabulary localisation (mIoU, accuracy, time, memory).
    #[serde(rename = "1")]
    Table1,
    /// Table II: grasp success on the simulated UR5.
    #[serde(rename = "2")]
    Table2,
    /// Table III: scene update against full rebuilds.
    #[serde(rename = "3")]
    Table3,
}

impl TableId {
    /// Every table, in order.
    pub const ALL: [TableId; 3] = [TableId::Table1, TableId::Table2, TableId::Table3];

    /// The table's number (1, 2 or 3).
    pub fn number(self) -> u8 {
        match self {
            Self::Table1 => 1,
            Self::Table2 => 2,
            Self::Table3 => 3,
        }
    }

    /// The `results.json` key (`table1`, ...).
    pub fn key(self) -> &'static str {
        match self {
            Self::Table1 => "table1",
            Self::Table2 => "table2",
            Self::Table3 => "table3",
        }
    }

    /// A one-line description.
    pub fn description(self) -> &'static str {
        match self {
            Self::Table1 => "open-vocabulary localisation: mIoU, accuracy, time per query, memory",
            Self::Table2 => "language-guided grasping on a simulated UR5 + 2F-85: success rate",
            Self::Table3 => "scene update after pick-and-place against full rebuilds",
        }
    }

    /// Parses "1", "2" or "3".
    pub fn from_name(name: &str) -> anyhow::Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.number().to_string() == name.trim())
            .ok_or_else(|| anyhow::anyhow!("unknown table {name:?}; valid tables: 1, 2, 3"))
    }
}

/// A method row of one table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MethodEntry {
    /// Method id (as in `results.json`).
    pub id: &'static str,
    /// The table the row belongs to.
    pub table: TableId,
    /// A one-line description.
    pub description: &'static str,
}

const fn method(id: &'static str, table: TableId, description: &'static str) -> MethodEntry {
    MethodEntry {
        id,
        table,
        description,
    }
}

/// Every method, table by table, in the paper's row order.
pub const METHODS: [MethodEntry; 13] = [
    method(
        "ours",
        TableId::Table1,
        "GaussianGrasper: 3D Gaussian field with EFD (latents + decoder), SAM-mask contrastive loss",
    ),
    method(
        "lerf",
        TableId::Table1,
        "LERF-style: multi-scale patch features distilled per pixel into the field (LERF*)",
    ),
    method(
        "lseg",
        TableId::Table1,
        "LSeg-like dense per-view features, no 3D field",
    ),
    method(
        "sam-clip",
        TableId::Table1,
        "the 2D pseudo-labels themselves: SAM masks scored by CLIP, per view",
    ),
    method(
        "ours-no-contrastive",
        TableId::Table1,
        "ours without the contrastive loss (ablation row)",
    ),
    method(
        "ours-no-distill-module",
        TableId::Table1,
        "ours without the distillation module: full 512-d features per Gaussian",
    ),
    method(
        "lseg+depth",
        TableId::Table2,
        "LSeg-like mask projected with measured depth, then grasp proposals",
    ),
    method(
        "lerf+grasp",
        TableId::Table2,
        "LERF-style mask with rendered depth, then grasp proposals",
    ),
    method(
        "ours-no-normal-filter",
        TableId::Table2,
        "ours without the normal-guided force-closure filter",
    ),
    method(
        "ours",
        TableId::Table2,
        "ours: query, proposals, normal-guided filter, UR5 execution",
    ),
    method(
        "ours-full",
        TableId::Table3,
        "ours, full reconstruction of the new scene from 16 views",
    ),
    method(
        "ours-update",
        TableId::Table3,
        "ours, update: move the object's Gaussians, fine-tune on 5 views",
    ),
    method(
        "lerf-full",
        TableId::Table3,
        "LERF-style full retrain from 16 views",
    ),
];

/// The method ids of one table, in row order.
pub fn methods_of(table: TableId) -> Vec<&'static str> {
    METHODS
        .iter()
        .filter(|m| m.table == table)
        .map(|m| m.id)
        .collect()
}

/// Every distinct method id, in registry order.
pub fn method_ids() -> Vec<&'static str> {
    let mut ids: Vec<&'static str> = Vec::new();
    for m in &METHODS {
        if !ids.contains(&m.id) {
            ids.push(m.id);
        }
    }
    ids
}

/// Checks a method id against the registry.
pub fn check_method(name: &str) -> anyhow::Result<&'static str> {
    method_ids()
        .into_iter()
        .find(|m| *m == name)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "unknown method {name:?}; valid methods: {}",
                method_ids().join(", ")
            )
        })
}

/// A named component that `--ablate` switches off.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ablation {
    /// The normal-guided force-closure grasp filter.
    NormalFilter,
    /// The contrastive loss on SAM masks.
    Contrastive,
    /// The SAM mask prior (masks used to pool CLIP features and sample pairs).
    SamPrior,
    /// The distillation module (latents + decoder); full features per Gaussian instead.
    DistillModule,
    /// The depth L1 loss of the reconstruction.
    DepthLoss,
    /// The normal loss (paper eq. 9) of the reconstruction.
    NormalLoss,
}

impl Ablation {
    /// Every ablation, in registry order.
    pub const ALL: [Ablation; 6] = [
        Ablation::NormalFilter,
        Ablation::Contrastive,
        Ablation::SamPrior,
        Ablation::DistillModule,
        Ablation::DepthLoss,
        Ablation::NormalLoss,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::NormalFilter => "normal-filter",
            Self::Contrastive => "contrastive",
            Self::SamPrior => "sam-prior",
            Self::DistillModule => "distill-module",
            Self::DepthLoss => "depth-loss",
            Self::NormalLoss => "normal-loss",
        }
    }

    /// A one-line description of what switching it off does.
    pub fn description(self) -> &'static str {
        match self {
            Self::NormalFilter => "grasp without the normal-guided force-closure filter (Table II)",
            Self::Contrastive => "train the feature field without the SAM-mask contrastive loss",
            Self::SamPrior => {
                "no SAM masks: CLIP features of fixed patches, no mask-based pair sampling"
            }
            Self::DistillModule => "no latent + decoder: distil full 512-d features per Gaussian",
            Self::DepthLoss => "reconstruct without the depth L1 loss",
            Self::NormalLoss => "reconstruct without the normal loss (paper eq. 9)",
        }
    }

    /// Parses a command-line name.
    pub fn from_name(name: &str) -> anyhow::Result<Self> {
        Self::ALL
            .into_iter()
            .find(|a| a.name() == name.trim())
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown ablation {name:?}; valid ablations: {}",
                    Self::ALL.map(Self::name).join(", ")
                )
            })
    }
}

/// Whether a component runs or is ablated (how `config.json` records every ablation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ComponentState {
    /// The component runs (default).
    Enabled,
    /// The component is switched off by `--ablate`.
    Ablated,
}

/// Checks a preset name (see [`crate::presets::presets`]).
pub fn check_preset(name: &str) -> anyhow::Result<&'static str> {
    crate::presets::presets()
        .into_iter()
        .map(|p| p.0)
        .find(|p| *p == name)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "unknown preset {name:?}; valid presets: {}",
                crate::presets::presets()
                    .iter()
                    .map(|p| p.0)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
}

/// The text `bench list` prints: methods per table, ablations, presets.
pub fn list_text() -> String {
    let mut s = String::from("Methods\n");
    for t in TableId::ALL {
        s += &format!("  Table {} ({})\n", t.number(), t.description());
        for m in METHODS.iter().filter(|m| m.table == t) {
            s += &format!("    {:<24} {}\n", m.id, m.description);
        }
    }
    s += "Ablations (--ablate NAME,...)\n";
    for a in Ablation::ALL {
        s += &format!("    {:<24} {}\n", a.name(), a.description());
    }
    s += "Presets (--preset NAME)\n";
    for (name, description) in crate::presets::presets() {
        s += &format!("    {name:<24} {description}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_names_are_unique_per_table_and_round_trip() {
        for t in TableId::ALL {
            let ids = methods_of(t);
            let mut sorted = ids.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), ids.len(), "{t:?}");
            assert_eq!(TableId::from_name(&t.number().to_string()).unwrap(), t);
        }
        for a in Ablation::ALL {
            assert_eq!(Ablation::from_name(a.name()).unwrap(), a);
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
        }
        assert_eq!(method_ids().len(), 12, "ours is in Tables I and II");
        let e = check_method("nope").unwrap_err().to_string();
        assert!(
            e.contains("nope") && e.contains("sam-clip") && e.contains("lerf-full"),
            "{e}"
        );
        let e = Ablation::from_name("x").unwrap_err().to_string();
        assert!(e.contains("normal-loss"), "{e}");
        assert!(check_preset("smoke").is_ok() && check_preset("huge").is_err());
    }
}
