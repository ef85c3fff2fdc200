//! Ablations and presets, and `bench list`: the methods come from the one
//! [`grasper::method::MethodRegistry`] of the run, ablations and presets are named here; every
//! name on the command line or in a config file is checked against them.

use grasper::method::MethodRegistry;
pub use grasper::method::{ComponentState, TableId};
use serde::{Deserialize, Serialize};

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

/// Parses a table number ("1", "2" or "3"), with the valid ones in the error.
pub fn parse_table(name: &str) -> anyhow::Result<TableId> {
    TableId::from_name(name)
        .map_err(|_| anyhow::anyhow!("unknown table {name:?}; valid tables: 1, 2, 3"))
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

/// The text `bench list` prints: the methods of `registry` per table, ablations, presets.
pub fn list_text(registry: &MethodRegistry, budget: &dyn Fn(&str) -> String) -> String {
    let mut s = String::from("Methods\n");
    for t in TableId::ALL {
        s += &format!("  Table {} ({})\n", t.number(), t.description());
        for m in registry.rows(t) {
            s += &format!("    {:<24} {}\n", m.id(), m.description());
        }
    }
    s += "Ablations (--ablate NAME,...)\n";
    for a in Ablation::ALL {
        s += &format!("    {:<24} {}\n", a.name(), a.description());
    }
    s += "Presets (--preset NAME)\n";
    for (name, description) in crate::presets::presets() {
        s += &format!("    {name:<24} {description}\n");
        let budget = budget(name);
        if !budget.is_empty() {
            s += &format!("    {:<24} {budget}\n", "");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_names_round_trip() {
        for t in TableId::ALL {
            assert_eq!(TableId::from_name(&t.number().to_string()).unwrap(), t);
        }
        for a in Ablation::ALL {
            assert_eq!(Ablation::from_name(a.name()).unwrap(), a);
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
        }
        let e = Ablation::from_name("x").unwrap_err().to_string();
        assert!(e.contains("normal-loss"), "{e}");
        assert!(check_preset("smoke").is_ok() && check_preset("huge").is_err());
        let list = list_text(&MethodRegistry::builtin(), &|_| String::new());
        assert!(
            list.contains("lseg+depth") && list.contains("normal-filter"),
            "{list}"
        );
    }
}
