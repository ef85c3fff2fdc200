//! Sweep of the normal filter's threshold `theta_thre` (paper Sec. III-C-3) on TRAINING seeds
//! (1000 onwards, never the default seed 0 or a held-out seed), with the pipeline's own
//! rendered normals: what `ours` executes in Table II, at each threshold.
//!
//! Per run seed 1000..1000+N, the preset's scenes are captured and `ours` is built exactly as
//! `bench run` builds it (Table I's stage: converged geometry and features, its queries
//! recorded as usual). Then, for every graspable object and proposal trial 0..T (the proposal
//! seeds of Table II's trials), the object cloud of `ours` (the >= 0.85 relevance mask of the
//! scan views back-projected with rendered depth, RENDERED normals), the same proposals as
//! Table II, and for each threshold the filter's execution order (passing proposals by score,
//! then the score-order fallback); the robot executes the first reachable proposal of that
//! order on the simulated UR5 + 2F-85, as `robots::execute_first_feasible` does (executions
//! are cached per proposal: the simulation is deterministic, so a proposal chosen at several
//! thresholds is simulated once). The row "score order" is the same without the filter.
//!
//! Success is Table II's: lifted 10 cm and held 3 s. Output: a table of success rate (95%
//! bootstrap CI over trials), the share of trials where no proposal passed (the fallback) and
//! the chosen threshold (highest success rate below 180 degrees, which passes everything; ties
//! to the larger threshold, which falls back less often), printed and written to `OUT/sweep.md`; each seed's run folder `OUT/seed-S`
//! resumes like any `bench run` folder.
//!
//! Run: `cargo run --release -p harness --example theta_sweep -- [N_SEEDS] [PRESET] [TRIALS] [OUT]`
//! (defaults 10, quick, 3, `out/theta_sweep`).

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;
use grasp::FilterConfig;
use grasper::clouds::FieldClouds;
use grasper::method::{GraspInputs, Method, TableId};
use grasper::query::{QueryEngine, canonical_embeddings, encode_query};
use harness::config::BenchConfig;
use harness::figures::ours_field;
use harness::grasping::reason_name;
use harness::grasping::{
    CloudProposals, cloud_cameras, cloud_proposals, filter_order_with, filter_use,
    graspable_objects, proposal_seed,
};
use harness::run::{OutMode, RunOptions, run_benchmark};
use harness::stages::{SceneInput, SceneResult, SceneStage};
use harness::table1::Table1Stage;
use metrics::{BootstrapConfig, FilterUse, TrialRecord};
use robots::{RobotModel, TrialOutcome, check_grasp, execute_grasp_with};

/// Thresholds swept (degrees; 180 passes every proposal that has contacts).
const THETAS_DEG: [u32; 11] = [5, 10, 15, 20, 25, 30, 40, 50, 60, 90, 180];
/// The method id of the score-order row.
const SCORE_ORDER: &str = "score-order";

fn theta_method(theta_deg: u32) -> String {
    format!("ours@theta={theta_deg:03}")
}

/// The sweep as a scene stage after Table I: one trial record per (threshold, object, trial).
struct SweepStage {
    trials: u32,
}

/// Cached reachability and outcomes of one proposal set.
struct Executions<'a, 'b, 'p> {
    input: &'a SceneInput<'b, 'p>,
    model: &'a RobotModel,
    target: u16,
    proposals: &'a CloudProposals,
    reachable: Vec<Option<bool>>,
    outcomes: HashMap<usize, TrialOutcome>,
}

impl Executions<'_, '_, '_> {
    fn reachable(&mut self, i: usize) -> anyhow::Result<bool> {
        if let Some(r) = self.reachable[i] {
            return Ok(r);
        }
        let i_in = self.input;
        let r = check_grasp(
            self.model,
            i_in.scene,
            i_in.catalogue,
            self.target,
            &self.proposals.grasps[i],
            &i_in.config.execution,
        )?
        .is_none();
        self.reachable[i] = Some(r);
        Ok(r)
    }

    /// What `robots::execute_first_feasible` does on `order`: the first reachable proposal,
    /// else the first (its planning failure). Returns the index, its outcome and whether it
    /// was reachable (executed).
    fn run(&mut self, order: &[usize]) -> anyhow::Result<Option<(usize, TrialOutcome, bool)>> {
        let mut chosen = None;
        for &i in order {
            if self.reachable(i)? {
                chosen = Some(i);
                break;
            }
        }
        let Some(i) = chosen.or(order.first().copied()) else {
            return Ok(None);
        };
        if !self.outcomes.contains_key(&i) {
            let i_in = self.input;
            let out = execute_grasp_with(
                self.model,
                i_in.scene,
                i_in.catalogue,
                self.target,
                &self.proposals.grasps[i],
                &i_in.config.execution,
            )?;
            self.outcomes.insert(i, out);
        }
        Ok(Some((i, self.outcomes[&i].clone(), chosen.is_some())))
    }
}

impl SceneStage for SweepStage {
    fn name(&self) -> &'static str {
        "theta-sweep"
    }

    fn table(&self) -> Option<TableId> {
        Some(TableId::Table2)
    }

    fn run(&self, input: &SceneInput<'_, '_>, out: &mut SceneResult) -> anyhow::Result<()> {
        let products = input
            .products
            .table1
            .get()
            .context("the sweep needs Table I's fields")?;
        let field = ours_field(input, products).context("Table I built no `ours` field")?;
        let ours: Arc<dyn Method> = input
            .registry
            .get("ours")
            .cloned()
            .context("no `ours` method")?;
        let models = input.models;
        let engine = QueryEngine::new(
            field,
            &models.text,
            input.grasper.query.clone(),
            input.backend,
        )?;
        let targets = graspable_objects(input);
        let queries = targets
            .iter()
            .map(|(_, type_name)| encode_query(&models.text, type_name))
            .collect::<Result<Vec<_>, _>>()?;
        let clouds = FieldClouds::build(&engine, &cloud_cameras(&products.fields.scans), &queries)?;
        let canonical = canonical_embeddings(&models.text)?;
        let model = RobotModel::ur5_2f85()?;
        let grasp_inputs = GraspInputs {
            scans: &products.fields.scans,
            scan_2d: &products.fields.scan_2d,
            engine: Some(&engine),
            clouds: Some(&clouds),
            canonical: &canonical,
            config: input.grasper,
        };
        input
            .progress
            .set_length(u64::from(self.trials) * targets.len() as u64);
        for (target, type_name) in targets {
            let q = encode_query(&models.text, type_name)?;
            let cloud = ours
                .object_cloud(&grasp_inputs, &q)?
                .context("`ours` builds no object cloud")?;
            for trial in 0..self.trials {
                let started = std::time::Instant::now();
                let record = |method: String, reason: String, lift_m: f64, f: Option<FilterUse>| {
                    TrialRecord {
                        scene: input.scene.name.clone(),
                        method,
                        target_type: type_name.to_owned(),
                        target_instance: target,
                        trial,
                        success: reason == "success",
                        reason,
                        lift_m,
                        seconds: started.elapsed().as_secs_f64(),
                        normal_filter: f,
                        engine: None,
                    }
                };
                let seed = proposal_seed(input, trial, target);
                let proposals = match cloud_proposals(input, &cloud, target, seed) {
                    Ok(p) => p,
                    Err(reason) => {
                        let reason = reason_name(reason);
                        for method in THETAS_DEG
                            .iter()
                            .map(|t| theta_method(*t))
                            .chain([SCORE_ORDER.to_owned()])
                        {
                            out.trial_records
                                .push(record(method, reason.clone(), 0.0, None));
                        }
                        input.progress.inc(1);
                        continue;
                    }
                };
                let mut exec = Executions {
                    input,
                    model: &model,
                    target,
                    proposals: &proposals,
                    reachable: vec![None; proposals.grasps.len()],
                    outcomes: HashMap::new(),
                };
                let outcome_reason =
                    |o: &TrialOutcome| o.failure.map_or_else(|| "success".to_owned(), reason_name);
                for theta in THETAS_DEG {
                    let cfg = FilterConfig {
                        theta_thre_rad: (theta as f32).to_radians(),
                        ..input.config.filter.clone()
                    };
                    let (order, filter) = filter_order_with(&proposals, &cfg)?;
                    let executed = exec.run(&order)?;
                    let reached = executed.as_ref().and_then(|(i, _, r)| r.then_some(*i));
                    let f = filter.map(|f| filter_use(&f, reached));
                    let (reason, lift) = executed.as_ref().map_or_else(
                        || ("no_proposal".to_owned(), 0.0),
                        |(_, o, _)| (outcome_reason(o), f64::from(o.lift_height_m)),
                    );
                    out.trial_records
                        .push(record(theta_method(theta), reason, lift, f));
                }
                let by_score: Vec<usize> = (0..proposals.grasps.len()).collect();
                let (reason, lift) = exec.run(&by_score)?.map_or_else(
                    || ("no_proposal".to_owned(), 0.0),
                    |(_, o, _)| (outcome_reason(&o), f64::from(o.lift_height_m)),
                );
                out.trial_records
                    .push(record(SCORE_ORDER.to_owned(), reason, lift, None));
                input.progress.inc(1);
            }
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let arg = |i: usize| std::env::args().nth(i);
    let n_seeds: u64 = arg(1).map(|s| s.parse()).transpose()?.unwrap_or(10);
    let preset = arg(2).unwrap_or_else(|| "quick".into());
    let trials: u32 = arg(3).map(|s| s.parse()).transpose()?.unwrap_or(3);
    let out = PathBuf::from(arg(4).unwrap_or_else(|| "out/theta_sweep".into()));
    let started = std::time::Instant::now();
    let multi = indicatif::MultiProgress::new();
    let mut records: Vec<TrialRecord> = Vec::new();
    let stages: Vec<Box<dyn SceneStage>> =
        vec![Box::new(Table1Stage), Box::new(SweepStage { trials })];
    let mut found = (0usize, 0usize);
    for seed in 1000..1000 + n_seeds {
        let mut config = BenchConfig::for_preset(&preset);
        config.seed = seed;
        config.methods = vec!["ours".into()];
        config.tables = vec![TableId::Table1, TableId::Table2];
        let registry = grasper::method::MethodRegistry::builtin();
        let opts = RunOptions {
            config: config.resolve_with(&registry)?,
            registry,
            out: out.join(format!("seed-{seed}")),
            shard: None,
            mode: OutMode::Resume,
            outputs: harness::run::RunOutputs::default(),
        };
        let summary = run_benchmark(&opts, &stages, &multi)
            .with_context(|| format!("training seed {seed}"))?;
        for f in &summary.results.failures {
            eprintln!("seed {seed}: {} failed: {}", f.stage, f.reason);
        }
        let d = &summary.results.detail;
        found.0 += d.query_records.iter().filter(|r| r.found).count();
        found.1 += d.query_records.len();
        records.extend(d.trial_records.iter().cloned());
    }
    let order: Vec<String> = THETAS_DEG
        .iter()
        .map(|t| theta_method(*t))
        .chain([SCORE_ORDER.to_owned()])
        .collect();
    let rows = metrics::tables::table2(&records, &order, &BootstrapConfig::default())?;
    let mut md = format!(
        "theta_thre sweep, preset {preset}, training seeds 1000..{}, {trials} proposal trials per \
         object, `ours` with its own rendered normals ({} trials per row; `ours` found its target \
         in {} of {} Table I records); {:.0} s\n\n\
         | theta_thre (deg) | success % [95% CI] | no proposal passed | executed grasp passed | failures |\n\
         |---|---:|---:|---:|---|\n",
        1000 + n_seeds - 1,
        rows.first().map_or(0, |r| r.trials),
        found.0,
        found.1,
        started.elapsed().as_secs_f64()
    );
    let mut best: Option<(u32, f64)> = None;
    for r in &rows {
        let share = |k: u32| {
            if r.filter_trials == 0 {
                "—".to_owned()
            } else {
                format!("{:.1}%", 100.0 * f64::from(k) / f64::from(r.filter_trials))
            }
        };
        let failures: Vec<String> = r.failures.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let label = r.method.strip_prefix("ours@theta=").map_or_else(
            || r.method.clone(),
            |t| t.trim_start_matches('0').to_owned(),
        );
        md += &format!(
            "| {label} | {:.1} [{:.1}, {:.1}] | {} | {} | {} |\n",
            100.0 * r.success_rate,
            100.0 * r.success_ci.lo,
            100.0 * r.success_ci.hi,
            share(r.filter_none_passed),
            share(r.filter_executed_passed),
            failures.join(", ")
        );
        // 180 degrees passes every proposal with contacts: a reference row, not a filter.
        if let Ok(theta) = label.parse::<u32>()
            && theta < 180
        {
            // Ties go to the larger threshold (fewer fallbacks).
            if best.is_none_or(|(_, rate)| r.success_rate >= rate - 1e-12) {
                best = Some((theta, r.success_rate));
            }
        }
    }
    if let Some((theta, rate)) = best {
        md += &format!(
            "\nchosen theta_thre: {theta} degrees ({:.1}% success)\n",
            100.0 * rate
        );
    }
    print!("{md}");
    std::fs::create_dir_all(&out)?;
    harness::capture::write_atomic(&out.join("sweep.md"), md.as_bytes())?;
    Ok(())
}
