//! The whole configuration checked before the first scene (issue 17, faults 3 and 4): every
//! section's range checks, the bootstrap settings, and table/method combinations that would
//! compute nothing. Each error is one line naming the section and key
//! (`[update] train_downsample = 0: ...`).

use anyhow::bail;
use grasper::method::MethodRegistry;

use crate::config::BenchConfig;
use crate::registry::TableId;

/// Prefixes a section's own error with the section, so the line names where the key lives.
fn section<E: std::fmt::Display>(name: &str, r: Result<(), E>) -> anyhow::Result<()> {
    r.map_err(|e| anyhow::anyhow!("[{name}] {e}"))
}

impl BenchConfig {
    /// Checks every section against its documented ranges and refuses requests that select
    /// nothing to compute: requested tables none of the requested methods has a row in, a
    /// requested method with no row in a requested table, Table II with `grasp_trials = 0`.
    /// Called by [`BenchConfig::resolve_with`] (after the methods are filled in).
    pub fn validate(&self, registry: &MethodRegistry) -> anyhow::Result<()> {
        let g = &self.grasper;
        section("grasper.geometry", g.geometry.validate())?;
        section("grasper.features", g.features.validate())?;
        check_query(&g.query)?;
        if g.ours_variant == grasper::features::FeatureVariant::Lerf {
            bail!("[grasper] ours_variant = lerf: the `ours` rows need an EFD variant");
        }
        section("update", self.update.validate())?;
        section("proposals", self.proposals.validate())?;
        section("filter", self.filter.validate())?;
        let theta = self.filter.theta_thre_rad;
        if !(theta > 0.0 && theta <= std::f32::consts::PI) {
            bail!("[filter] theta_thre_rad = {theta}: must be in (0, pi] (radians)");
        }
        section("execution", self.execution.validate())?;
        section("sensor", self.sensor.validate())?;
        let max = crate::config::MAX_SENSOR_NOISE_SCALE;
        if !(0.0..=max).contains(&self.sensor_noise_scale) {
            bail!(
                "sensor_noise_scale = {}: must be in [0, {max}] (0 = no sensor error, 1 = the \
                 configured sensor)",
                self.sensor_noise_scale
            );
        }
        let max = crate::config::MAX_MODEL_ERROR_SCALE;
        if !(0.0..=max).contains(&self.model_error_scale) {
            bail!(
                "model_error_scale = {}: must be in [0, {max}] (0 = ideal 2D models, 1 = the \
                 configured models)",
                self.model_error_scale
            );
        }
        section("sensor", self.effective_sensor().validate())?;
        if !(0.0..=1.0).contains(&self.clutter) {
            bail!(
                "clutter = {}: must be in [0, 1] (0 = objects apart, 1 = tight groups)",
                self.clutter
            );
        }
        let m = &self.models_2d;
        section("models_2d.sam", m.sam.validate())?;
        section("models_2d.clip", m.clip.recognition.validate())?;
        section("models_2d.lseg", m.lseg.validate())?;
        section("models_2d.patch", m.patch.validate())?;
        let b = &self.bootstrap;
        if b.resamples == 0 {
            bail!("[bootstrap] resamples = 0: must be at least 1");
        }
        if !(b.confidence > 0.0 && b.confidence < 1.0) {
            bail!(
                "[bootstrap] confidence = {}: must be in (0, 1), e.g. 0.95",
                b.confidence
            );
        }
        self.check_combinations(registry)
    }

    /// Tables and methods that select nothing (see [`Self::validate`]).
    fn check_combinations(&self, registry: &MethodRegistry) -> anyhow::Result<()> {
        let tables = self
            .tables
            .iter()
            .map(|t| t.number().to_string())
            .collect::<Vec<_>>()
            .join(",");
        // A table some requested methods leave empty stays allowed (it is reported empty, as
        // with `--methods ours,lseg` and every table); a selection with nothing to compute is not.
        if self
            .tables
            .iter()
            .all(|&t| self.methods_of(registry, t).is_empty())
        {
            let [t] = self.tables[..] else {
                bail!(
                    "--tables {tables} --methods {}: no requested method has a row in any of \
                     the requested tables (see bench list)",
                    self.methods.join(",")
                );
            };
            bail!(
                "--tables {tables} --methods {}: no requested method has a row in table {}; \
                 its methods: {}",
                self.methods.join(","),
                t.number(),
                registry.row_ids(t).join(", ")
            );
        }
        for m in &self.methods {
            if !self
                .tables
                .iter()
                .any(|t| registry.row_ids(*t).contains(&m.as_str()))
            {
                bail!(
                    "--tables {tables} --methods {}: method {m} has no row in the requested \
                     tables (its tables: {})",
                    self.methods.join(","),
                    TableId::ALL
                        .into_iter()
                        .filter(|t| registry.row_ids(*t).contains(&m.as_str()))
                        .map(|t| t.number().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
        if self.tables.contains(&TableId::Table2) && self.grasp_trials == 0 {
            bail!("grasp_trials = 0: Table II needs at least 1 grasp trial per object");
        }
        Ok(())
    }
}

/// `[grasper.query]`: the query engine has no range checks of its own.
fn check_query(q: &grasper::query::QueryConfig) -> anyhow::Result<()> {
    let unit = [("threshold", q.threshold), ("min_opacity", q.min_opacity)];
    for (key, v) in unit {
        if !(0.0..=1.0).contains(&v) {
            bail!("[grasper.query] {key} = {v}: must be in [0, 1]");
        }
    }
    let positive = [
        ("temperature", q.temperature),
        ("outlier_voxel_m", q.outlier_voxel_m),
    ];
    for (key, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            bail!("[grasper.query] {key} = {v}: must be positive and finite");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigFile;

    fn resolve_with_file(toml: &str, f: impl FnOnce(&mut BenchConfig)) -> anyhow::Result<()> {
        let mut c = BenchConfig::for_preset("smoke");
        ConfigFile::parse(toml)?.apply(&mut c)?;
        f(&mut c);
        c.resolve().map(|_| ())
    }

    #[test]
    fn every_preset_default_is_valid() {
        for p in ["paper", "quick", "smoke"] {
            BenchConfig::for_preset(p).resolve().unwrap();
        }
    }

    /// Issue 17, fault 3: configuration errors are found before any scene runs, naming the key.
    #[test]
    fn each_section_is_checked_naming_the_key() {
        let cases = [
            (
                "[bootstrap]\nresamples = 0\n",
                "[bootstrap] resamples = 0: must be at least 1",
            ),
            (
                "[bootstrap]\nconfidence = 1.5\n",
                "[bootstrap] confidence = 1.5: must be in (0, 1)",
            ),
            ("[update]\ntrain_downsample = 0\n", "[update] "),
            (
                "[grasper.features]\nlatent_dim = 0\n",
                "[grasper.features] ",
            ),
            (
                "[grasper.geometry]\ntrain_downsample = 0\n",
                "[grasper.geometry] ",
            ),
            (
                "[grasper.query]\nthreshold = 2.0\n",
                "[grasper.query] threshold = 2: must be in [0, 1]",
            ),
            ("[filter]\ntheta_thre_rad = -1.0\n", "[filter] "),
            (
                "[filter]\ntheta_thre_rad = 4.0\n",
                "[filter] theta_thre_rad = 4: must be in (0, pi]",
            ),
            ("[execution]\nlift_m = 0.0\n", "[execution] "),
            ("[sensor]\nrandom_dropout_fraction = 2.0\n", "[sensor] "),
            ("[proposals]\ntop_k = 0\n", "[proposals] "),
        ];
        for (toml, want) in cases {
            let e = resolve_with_file(toml, |_| {}).unwrap_err().to_string();
            assert!(e.starts_with(want), "{toml}: {e}");
        }
    }

    /// Issue 17, fault 4: requests that select nothing are refused naming tables and methods.
    #[test]
    fn impossible_table_method_combinations_are_refused() {
        let e = resolve_with_file("", |c| {
            c.tables = vec![TableId::Table1];
            c.methods = vec!["lerf-full".into()];
        })
        .unwrap_err()
        .to_string();
        assert_eq!(
            e,
            "--tables 1 --methods lerf-full: no requested method has a row in table 1; its \
             methods: ours, lerf, lseg, sam-clip, ours-no-contrastive, ours-no-distill-module, ours-no-efd"
        );
        let e = resolve_with_file("grasp_trials = 0\n", |c| c.tables = vec![TableId::Table2])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "grasp_trials = 0: Table II needs at least 1 grasp trial per object"
        );
        resolve_with_file("grasp_trials = 0\n", |c| c.tables = vec![TableId::Table1]).unwrap();
        // Every table with methods of Tables I and II only: Table III is reported empty.
        resolve_with_file("", |c| c.methods = vec!["ours".into(), "lseg".into()]).unwrap();
        let e = resolve_with_file("", |c| {
            c.tables = vec![TableId::Table1];
            c.methods = vec!["lseg".into(), "lseg+depth".into()];
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("method lseg+depth has no row in the requested tables (its tables: 2)"),
            "{e}"
        );
    }
}
