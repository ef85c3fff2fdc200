//! `bench sweep`: one run per point of a grid over one or two run parameters, every point on
//! the same scenes and seeds (paired), resumable and shardable like `bench run`.
//!
//! Layout of a sweep folder `DIR`:
//! - `sweep-plan.json` ([`crate::sweep_plan`]): the swept keys and values, the points and the scenes (written first;
//!   a rerun with another plan is refused unless `--force`);
//! - `points/<point>/`: each point's run folder (`bench run`'s layout), written by an
//!   unsharded sweep or assembled by `--collect`;
//! - `jobs/<point>/<scene>/`: with `--shard I/N`, one run folder per job (point x scene);
//! - `sweep.json` (schema [`crate::sweep_plan::SWEEP_SCHEMA`]), `sweep.md` and `sweep.html`: see
//!   [`crate::sweep_report`].
//!
//! The jobs of a sweep are its points x scenes, numbered `j = p * S + s` (point p in plan
//! order, scene s among the run's S scenes); `--shard I/N` runs the jobs with `j mod N = I -
//! 1`, so `--shard J/T` with T the number of jobs runs job J alone (`--plan` prints those
//! commands).

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};

use crate::config::{BenchConfig, Shard};
use crate::results::RESULTS_FILE;
use crate::run::{OutMode, RunOptions, run_benchmark, run_hash, table_stages};
use crate::sweep_plan::{
    Axis, JOBS_DIR, PLAN_FILE, PLAN_SCHEMA, POINTS_DIR, PlanPoint, SweepKey, SweepPlan, read_plan,
    show_value,
};

/// What `bench sweep` was asked (built by the command line).
#[derive(Clone, Debug)]
pub struct SweepRequest {
    /// The run every point starts from (resolved; `out` is the sweep folder, `shard` the
    /// sweep's shard over jobs, `mode` resume or start over).
    pub base: RunOptions,
    /// The swept keys.
    pub axes: Vec<Axis>,
}

/// The configuration of one point: the base with the point's values, resolved again.
fn point_config(base: &RunOptions, values: &[(SweepKey, f64)]) -> anyhow::Result<BenchConfig> {
    let mut c = base.config.clone();
    for (k, v) in values {
        k.apply(&mut c, *v);
    }
    c.resolve_with(&base.registry).with_context(|| {
        format!(
            "sweep point {}",
            values
                .iter()
                .map(|(k, v)| format!("{}={}", k.name(), show_value(*v)))
                .collect::<Vec<_>>()
                .join(", ")
        )
    })
}

/// The plan of a request: every point's configuration is built and checked here, before any
/// work.
pub fn plan(req: &SweepRequest) -> anyhow::Result<(SweepPlan, Vec<BenchConfig>)> {
    let mut grid: Vec<Vec<(SweepKey, f64)>> = vec![Vec::new()];
    for axis in &req.axes {
        grid = grid
            .into_iter()
            .flat_map(|prefix| {
                axis.values.iter().map(move |v| {
                    let mut p = prefix.clone();
                    p.push((axis.key, *v));
                    p
                })
            })
            .collect();
    }
    let stages = table_stages();
    let mut points = Vec::new();
    let mut configs = Vec::new();
    for values in grid {
        let config = point_config(&req.base, &values)?;
        let name = values
            .iter()
            .map(|(k, v)| format!("{}-{}", k.name(), show_value(*v)))
            .collect::<Vec<_>>()
            .join("__");
        points.push(PlanPoint {
            name,
            values,
            config_hash: run_hash(&config, &stages)?,
        });
        configs.push(config);
    }
    let c = &req.base.config;
    let catalogue = scenes::catalogue::Catalogue::standard();
    let scenes: Vec<String> = scenes::presets::Preset::from_name(&c.preset)?
        .requests(c.seed, &catalogue)?
        .into_iter()
        .map(|r| r.name)
        .collect();
    for s in &c.scenes {
        if !scenes.contains(s) {
            bail!(
                "unknown scene {s:?} in preset {}; valid scenes: {}",
                c.preset,
                scenes.join(", ")
            );
        }
    }
    let scenes = scenes
        .into_iter()
        .filter(|s| c.scenes.is_empty() || c.scenes.contains(s))
        .collect();
    Ok((
        SweepPlan {
            schema: PLAN_SCHEMA.to_owned(),
            axes: req.axes.clone(),
            points,
            scenes,
            preset: c.preset.clone(),
            seed: c.seed,
        },
        configs,
    ))
}

/// The sweep's entries in its folder (what `--force` removes).
const SWEEP_ENTRIES: [&str; 6] = [
    PLAN_FILE,
    POINTS_DIR,
    JOBS_DIR,
    crate::sweep_report::SWEEP_JSON,
    crate::sweep_report::SWEEP_MD,
    crate::sweep_report::SWEEP_HTML,
];

/// Creates the sweep folder and writes the plan; an existing plan must be the same (else
/// refused unless `--force`, which removes the sweep's entries first). A shard's `--force`
/// (`sharded`) removes nothing here: the other jobs may share the folder; it replaces the
/// plan, and each of its jobs starts its own run folder over.
fn prepare(dir: &Path, plan: &SweepPlan, mode: OutMode, sharded: bool) -> anyhow::Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("sweep output {} exists and is not a folder", dir.display());
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create sweep folder {}", dir.display()))?;
    if mode == OutMode::StartOver && sharded {
        // Nothing removed.
    } else if mode == OutMode::StartOver {
        crate::run::remove_entries(dir, &SWEEP_ENTRIES)?;
    } else if dir.join(PLAN_FILE).exists() {
        let old = read_plan(dir)?;
        if old != *plan {
            bail!(
                "sweep folder {} holds another sweep (other keys, values, scenes or \
                 configuration); pass --force to start over",
                dir.display()
            );
        }
    } else if std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        // Hidden entries are other jobs' plan files being written.
        .any(|e| e.is_ok_and(|e| !e.file_name().to_string_lossy().starts_with('.')))
    {
        bail!(
            "sweep folder {} exists and is not empty and holds no sweep (pass --force to \
             overwrite)",
            dir.display()
        );
    }
    write_plan(dir, plan)
}

/// Writes `dir/sweep-plan.json` through a temporary file of this process's own and a rename,
/// so that the jobs of one sweep may start into the same folder at once (they write the same
/// plan).
fn write_plan(dir: &Path, plan: &SweepPlan) -> anyhow::Result<()> {
    let path = dir.join(PLAN_FILE);
    let tmp = dir.join(format!(".{PLAN_FILE}.{}.partial", std::process::id()));
    let text = serde_json::to_string_pretty(plan).context("serialising the sweep plan")?;
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
}

/// What one invocation did, job by job.
#[derive(Clone, Debug, Default)]
pub struct SweepSummary {
    /// (point, scenes computed, scenes resumed), per point or job run.
    pub runs: Vec<(String, usize, usize)>,
    /// What `sweep.json` holds, when it was written (an unsharded sweep, every point done).
    pub results: Option<crate::sweep_report::SweepResults>,
}

/// Runs the sweep (or this shard's jobs) into the request's folder; an unsharded sweep then
/// writes `sweep.json`, `sweep.md` and `sweep.html`.
pub fn run_sweep(
    req: &SweepRequest,
    multi: &indicatif::MultiProgress,
) -> anyhow::Result<SweepSummary> {
    let (plan, configs) = plan(req)?;
    let dir = &req.base.out;
    prepare(dir, &plan, req.base.mode, req.base.shard.is_some())?;
    let stages = table_stages();
    let mut summary = SweepSummary::default();
    let scene_count = plan.scenes.len();
    for (p, (point, config)) in plan.points.iter().zip(&configs).enumerate() {
        let mut run = |out: PathBuf, shard: Option<Shard>, label: String| -> anyhow::Result<()> {
            let opts = RunOptions {
                config: config.clone(),
                out,
                shard,
                // An unsharded --force cleared the sweep folder, so its runs resume nothing;
                // a shard's --force starts each of its own jobs over.
                mode: if shard.is_some() {
                    req.base.mode
                } else {
                    OutMode::Resume
                },
                ..req.base.clone()
            };
            if multi.is_hidden() {
                eprintln!("sweep: {label}");
            } else {
                multi.println(format!("sweep: {label}")).ok();
            }
            let s = run_benchmark(&opts, &stages, multi).with_context(|| label.clone())?;
            summary
                .runs
                .push((label, s.computed.len(), s.skipped.len()));
            Ok(())
        };
        match req.base.shard {
            None => run(
                dir.join(POINTS_DIR).join(&point.name),
                None,
                format!("point {} ({}/{})", point.name, p + 1, plan.points.len()),
            )?,
            Some(shard) => {
                for (s, scene) in plan.scenes.iter().enumerate() {
                    let job = p * scene_count + s;
                    if !shard.contains(job) {
                        continue;
                    }
                    run(
                        dir.join(JOBS_DIR).join(&point.name).join(scene),
                        Some(Shard {
                            index: s as u32 + 1,
                            count: scene_count as u32,
                        }),
                        format!(
                            "job {}/{}: point {}, scene {scene}",
                            job + 1,
                            plan.jobs(),
                            point.name
                        ),
                    )?;
                }
            }
        }
    }
    if req.base.shard.is_none() {
        summary.results = Some(crate::sweep_report::write_outputs(dir, &plan)?);
    }
    Ok(summary)
}

/// `bench sweep --collect DIR...` (and `bench merge` of sweep folders): checks the folders
/// hold the same plan, assembles every point's run folder in `out/points/` (a complete point
/// folder as it is, else the point's job folders merged as `bench merge` does), then writes
/// `sweep.json`, `sweep.md` and `sweep.html` to `out`. `out` may be one of the folders.
pub fn collect(out: &Path, dirs: &[PathBuf]) -> anyhow::Result<crate::sweep_report::SweepResults> {
    let Some(first) = dirs.first() else {
        bail!("bench sweep --collect needs at least one sweep folder");
    };
    let plan = read_plan(first)?;
    for d in &dirs[1..] {
        if read_plan(d)? != plan {
            bail!(
                "sweep folder {} holds another sweep than {} (their {PLAN_FILE} differ)",
                d.display(),
                first.display()
            );
        }
    }
    if out.join(PLAN_FILE).exists() {
        if read_plan(out)? != plan {
            bail!(
                "output {} holds another sweep (its {PLAN_FILE} differs)",
                out.display()
            );
        }
    } else {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        write_plan(out, &plan)?;
    }
    for (p, point) in plan.points.iter().enumerate() {
        let target = out.join(POINTS_DIR).join(&point.name);
        if point_complete(&target, &plan, point)? {
            continue;
        }
        let whole = dirs
            .iter()
            .map(|d| d.join(POINTS_DIR).join(&point.name))
            .find(|d| point_complete(d, &plan, point).unwrap_or(false));
        let sources: Vec<PathBuf> = match whole {
            Some(d) => vec![d],
            None => plan
                .scenes
                .iter()
                .enumerate()
                .map(|(s, scene)| {
                    dirs.iter()
                        .map(|d| d.join(JOBS_DIR).join(&point.name).join(scene))
                        .find(|j| {
                            j.join(crate::results::PER_SCENE_DIR)
                                .join(format!("{scene}.json"))
                                .exists()
                        })
                        .with_context(|| {
                            let job = p * plan.scenes.len() + s + 1;
                            format!(
                                "point {} lacks scene {scene}: job {job}/{} has not run (run \
                                 bench sweep with the same arguments and --shard {job}/{})",
                                point.name,
                                plan.jobs(),
                                plan.jobs()
                            )
                        })
                })
                .collect::<anyhow::Result<_>>()?,
        };
        if target.exists() {
            std::fs::remove_dir_all(&target)
                .with_context(|| format!("cannot replace {}", target.display()))?;
        }
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        crate::run::merge(&target, &sources)
            .with_context(|| format!("assembling point {}", point.name))?;
    }
    crate::sweep_report::write_outputs(out, &plan)
}

/// Whether `dir` holds the point's whole run: its `results.json` with the point's
/// `config_hash` and every scene of the plan.
fn point_complete(dir: &Path, plan: &SweepPlan, point: &PlanPoint) -> anyhow::Result<bool> {
    let path = dir.join(RESULTS_FILE);
    if !path.exists() {
        return Ok(false);
    }
    let r: crate::results::RunResults = crate::run::read_json(&path)?;
    Ok(r.config_hash == point.config_hash && r.scenes == plan.scenes)
}

/// `bench sweep --plan`: one command per job (the sweep's own command line with `--shard
/// J/T`), then the command that collects them.
pub fn plan_lines(plan: &SweepPlan, argv: &[String], out: &Path) -> Vec<String> {
    let quote = |a: &str| {
        if !a.is_empty()
            && a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_=./,:+@%".contains(c))
        {
            a.to_owned()
        } else {
            format!("'{}'", a.replace('\'', r"'\''"))
        }
    };
    // The sweep's arguments without the ones each job line sets itself.
    let mut args: Vec<String> = Vec::new();
    let mut skip_next = false;
    for a in argv.iter().skip(1) {
        if skip_next {
            skip_next = false;
            continue;
        }
        match a.as_str() {
            "--plan" | "--force" => {}
            "--shard" => skip_next = true,
            _ if a.starts_with("--shard=") => {}
            _ => args.push(quote(a)),
        }
    }
    let program = argv.first().map_or("bench".to_owned(), |p| quote(p));
    let t = plan.jobs();
    let mut lines: Vec<String> = (1..=t)
        .map(|j| format!("{program} {} --shard {j}/{t}", args.join(" ")))
        .collect();
    lines.push(format!(
        "{program} sweep --collect {}",
        quote(&out.display().to_string())
    ));
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_lines_run_each_job_and_then_collect() {
        let plan = SweepPlan {
            schema: PLAN_SCHEMA.into(),
            axes: Vec::new(),
            points: vec![
                PlanPoint {
                    name: "a".into(),
                    values: Vec::new(),
                    config_hash: String::new(),
                },
                PlanPoint {
                    name: "b".into(),
                    values: Vec::new(),
                    config_hash: String::new(),
                },
            ],
            scenes: vec!["s0".into(), "s1".into(), "s2".into()],
            preset: "quick".into(),
            seed: 0,
        };
        let argv: Vec<String> = [
            "bench",
            "sweep",
            "--plan",
            "--vary",
            "views=4,8",
            "--shard",
            "1/2",
            "--out",
            "d x",
        ]
        .into_iter()
        .map(str::to_owned)
        .collect();
        let lines = plan_lines(&plan, &argv, Path::new("d x"));
        assert_eq!(lines.len(), 7);
        assert_eq!(
            lines[0],
            "bench sweep --vary views=4,8 --out 'd x' --shard 1/6"
        );
        assert!(lines[5].ends_with("--shard 6/6"));
        assert_eq!(lines[6], "bench sweep --collect 'd x'");
    }
}
