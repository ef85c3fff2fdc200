//! The plan of a `bench sweep`: the keys a sweep can vary, their values, the grid of points
//! and the folder names (`sweep-plan.json`); see [`crate::sweep`].

use std::path::Path;

use anyhow::{Context as _, bail};
use serde::{Deserialize, Serialize};

use crate::config::{BenchConfig, MAX_MODEL_ERROR_SCALE, MAX_SENSOR_NOISE_SCALE};

/// The `schema` of `sweep-plan.json`.
pub const PLAN_SCHEMA: &str = "ggbench-sweep-plan/v1";
/// The `schema` of `sweep.json`.
pub const SWEEP_SCHEMA: &str = "ggbench-sweep/v1";
/// The plan file of a sweep folder.
pub const PLAN_FILE: &str = "sweep-plan.json";
/// The points' run folders.
pub const POINTS_DIR: &str = "points";
/// The jobs' run folders of a sharded sweep.
pub const JOBS_DIR: &str = "jobs";
/// Most swept keys of one sweep.
pub const MAX_KEYS: usize = 2;

/// A run parameter a sweep can vary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepKey {
    /// Scan views the stages use (`views`, the first N of 16), an integer in 1..=16.
    Views,
    /// [`BenchConfig::sensor_noise_scale`]: 0 = no sensor error, 1 = the D455 model.
    SensorNoiseScale,
    /// [`BenchConfig::model_error_scale`]: 0 = ideal 2D models, 1 = the documented errors.
    ModelErrorScale,
    /// [`BenchConfig::clutter`]: scene clutter in [0, 1].
    Clutter,
    /// The normal filter's threshold on the sum of the two contact angles (degrees; the
    /// run's `filter.theta_thre_rad`), in (0, 180].
    ThetaThreDeg,
}

impl SweepKey {
    /// Every key, in the order `bench sweep --help` lists them.
    pub const ALL: [SweepKey; 5] = [
        SweepKey::Views,
        SweepKey::SensorNoiseScale,
        SweepKey::ModelErrorScale,
        SweepKey::Clutter,
        SweepKey::ThetaThreDeg,
    ];

    /// The key as written in `--vary KEY=...`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Views => "views",
            Self::SensorNoiseScale => "sensor_noise_scale",
            Self::ModelErrorScale => "model_error_scale",
            Self::Clutter => "clutter",
            Self::ThetaThreDeg => "theta_thre_deg",
        }
    }

    /// What values the key takes, for refusals and `--help`.
    pub fn range(self) -> String {
        match self {
            Self::Views => "integers in 1..=16".to_owned(),
            Self::SensorNoiseScale => format!("numbers in [0, {MAX_SENSOR_NOISE_SCALE}]"),
            Self::ModelErrorScale => format!("numbers in [0, {MAX_MODEL_ERROR_SCALE}]"),
            Self::Clutter => "numbers in [0, 1]".to_owned(),
            Self::ThetaThreDeg => "degrees in (0, 180]".to_owned(),
        }
    }

    /// The axis label of the key's plots.
    pub fn axis_label(self) -> &'static str {
        match self {
            Self::Views => "scan views",
            Self::SensorNoiseScale => "sensor noise scale (0 = ideal, 1 = D455)",
            Self::ModelErrorScale => "2D-model error scale (0 = ideal, 1 = default)",
            Self::Clutter => "scene clutter",
            Self::ThetaThreDeg => "normal filter threshold (degrees)",
        }
    }

    /// The key named `name`, or a refusal listing every key with its range.
    pub fn from_name(name: &str) -> anyhow::Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| {
                anyhow::anyhow!("unknown sweep key `{name}`; valid keys: {}", keys_help())
            })
    }

    /// Parses one value of the key, refusing a wrong type or a value out of range.
    pub fn parse_value(self, text: &str) -> anyhow::Result<f64> {
        let bad = || {
            anyhow::anyhow!(
                "`{}={text}`: `{}` takes {}",
                self.name(),
                self.name(),
                self.range()
            )
        };
        let v: f64 = text.trim().parse().map_err(|_| bad())?;
        let ok = v.is_finite()
            && match self {
                Self::Views => v.fract() == 0.0 && (1.0..=16.0).contains(&v),
                Self::SensorNoiseScale => (0.0..=f64::from(MAX_SENSOR_NOISE_SCALE)).contains(&v),
                Self::ModelErrorScale => (0.0..=f64::from(MAX_MODEL_ERROR_SCALE)).contains(&v),
                Self::Clutter => (0.0..=1.0).contains(&v),
                Self::ThetaThreDeg => v > 0.0 && v <= 180.0,
            };
        if ok { Ok(v) } else { Err(bad()) }
    }

    /// Sets the key to `value` in `config`.
    pub fn apply(self, config: &mut BenchConfig, value: f64) {
        match self {
            Self::Views => config.views = value as u32,
            Self::SensorNoiseScale => config.sensor_noise_scale = value as f32,
            Self::ModelErrorScale => config.model_error_scale = value as f32,
            Self::Clutter => config.clutter = value as f32,
            Self::ThetaThreDeg => config.filter.theta_thre_rad = (value as f32).to_radians(),
        }
    }
}

/// Every key with its range, for refusals.
pub fn keys_help() -> String {
    SweepKey::ALL
        .iter()
        .map(|k| format!("{} ({})", k.name(), k.range()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A value as written in point names and tables (`4`, `0.5`).
pub fn show_value(v: f64) -> String {
    format!("{v}")
}

/// One swept key and its values, in the order given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// The key.
    pub key: SweepKey,
    /// Its values, distinct, in the order given.
    pub values: Vec<f64>,
}

/// Parses `--vary KEY=V1,V2,...` arguments (and the `[sweep] vary` entries): one or two keys,
/// each at most once, with distinct values, and at least two points in all. Every refusal
/// names the key and its allowed range.
pub fn parse_axes(vary: &[String]) -> anyhow::Result<Vec<Axis>> {
    if vary.is_empty() {
        bail!(
            "bench sweep needs --vary KEY=V1,V2,... (or `vary` in the [sweep] section of \
             --config); keys: {}",
            keys_help()
        );
    }
    if vary.len() > MAX_KEYS {
        bail!(
            "at most {MAX_KEYS} swept keys, got {}: {}",
            vary.len(),
            vary.join(" ")
        );
    }
    let mut axes: Vec<Axis> = Vec::new();
    for v in vary {
        let Some((name, values)) = v.split_once('=') else {
            bail!("--vary {v:?}: expected KEY=V1,V2,... (e.g. views=4,8,12,16)");
        };
        let key = SweepKey::from_name(name.trim())?;
        if axes.iter().any(|a| a.key == key) {
            bail!("sweep key `{}` given twice", key.name());
        }
        let mut parsed = Vec::new();
        for t in values.split(',') {
            let x = key.parse_value(t)?;
            if parsed.contains(&x) {
                bail!("`{}`: value {t} given twice", key.name());
            }
            parsed.push(x);
        }
        axes.push(Axis {
            key,
            values: parsed,
        });
    }
    let points: usize = axes.iter().map(|a| a.values.len()).product();
    if points < 2 {
        bail!(
            "a sweep needs at least two points; {} gives one (give a key two or more values)",
            vary.join(" ")
        );
    }
    Ok(axes)
}

/// One point of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanPoint {
    /// Folder name: `key-value` per key, joined by `__` (`views-4`,
    /// `sensor_noise_scale-2__theta_thre_deg-45`).
    pub name: String,
    /// The value of each swept key, in axis order.
    pub values: Vec<(SweepKey, f64)>,
    /// The point's `config_hash` (as `bench run` records it).
    pub config_hash: String,
}

/// `sweep-plan.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPlan {
    /// Always [`PLAN_SCHEMA`].
    pub schema: String,
    /// The swept keys and values.
    pub axes: Vec<Axis>,
    /// The grid, first key outermost.
    pub points: Vec<PlanPoint>,
    /// The scenes every point runs, in preset order.
    pub scenes: Vec<String>,
    /// Preset name.
    pub preset: String,
    /// Run seed (the same for every point).
    pub seed: u64,
}

impl SweepPlan {
    /// Jobs of the sweep (points x scenes).
    pub fn jobs(&self) -> usize {
        self.points.len() * self.scenes.len()
    }
}

/// Reads a sweep folder's plan, naming the file on failure.
pub fn read_plan(dir: &Path) -> anyhow::Result<SweepPlan> {
    let path = dir.join(PLAN_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{} is not a sweep folder: cannot read {PLAN_FILE}",
            dir.display()
        )
    })?;
    let plan: SweepPlan = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a valid sweep plan", path.display()))?;
    if plan.schema != PLAN_SCHEMA {
        bail!(
            "{}: schema {:?}, expected {PLAN_SCHEMA:?}",
            path.display(),
            plan.schema
        );
    }
    Ok(plan)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vary_arguments_are_checked_before_any_work() {
        let axes = parse_axes(&["views=4,8".into(), "clutter=0,0.5".into()]).unwrap();
        assert_eq!(axes.len(), 2);
        assert_eq!(axes[1].values, vec![0.0, 0.5]);
        for (vary, says) in [
            (vec!["frobs=1,2"], "unknown sweep key `frobs`"),
            (vec!["views=4.5,8"], "`views` takes integers in 1..=16"),
            (vec!["views=0,8"], "integers in 1..=16"),
            (vec!["views=a,8"], "integers in 1..=16"),
            (vec!["sensor_noise_scale=-1,1"], "[0, 8]"),
            (vec!["model_error_scale=0,5"], "[0, 4]"),
            (vec!["theta_thre_deg=0,90"], "(0, 180]"),
            (vec!["clutter=0,1.5"], "[0, 1]"),
            (vec!["views=4"], "at least two points"),
            (vec!["views=4,4"], "given twice"),
            (vec!["views=4,8", "views=12,16"], "given twice"),
            (
                vec!["views=4,8", "clutter=0,1", "model_error_scale=0,1"],
                "at most 2",
            ),
            (vec!["views"], "expected KEY=V1,V2"),
            (vec![], "needs --vary"),
        ] {
            let vary: Vec<String> = vary.into_iter().map(str::to_owned).collect();
            let e = parse_axes(&vary).unwrap_err().to_string();
            assert!(e.contains(says), "{vary:?}: {e}");
        }
    }

    #[test]
    fn each_key_sets_its_run_parameter() {
        let mut c = BenchConfig::default();
        SweepKey::Views.apply(&mut c, 4.0);
        SweepKey::SensorNoiseScale.apply(&mut c, 2.0);
        SweepKey::ModelErrorScale.apply(&mut c, 0.5);
        SweepKey::Clutter.apply(&mut c, 0.25);
        SweepKey::ThetaThreDeg.apply(&mut c, 45.0);
        assert_eq!(c.views, 4);
        assert_eq!(c.sensor_noise_scale, 2.0);
        assert_eq!(c.model_error_scale, 0.5);
        assert_eq!(c.clutter, 0.25);
        assert!((c.filter.theta_thre_rad - std::f32::consts::FRAC_PI_4).abs() < 1e-6);
        // The default values leave the configuration (and so its hash) as a plain run's.
        let mut d = BenchConfig::default();
        SweepKey::SensorNoiseScale.apply(&mut d, 1.0);
        SweepKey::ModelErrorScale.apply(&mut d, 1.0);
        SweepKey::Clutter.apply(&mut d, 0.0);
        SweepKey::ThetaThreDeg.apply(&mut d, 90.0);
        assert_eq!(d, BenchConfig::default());
    }
}
