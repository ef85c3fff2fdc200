//! The `bench` command line (clap derive, one subcommand per job).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand, ValueEnum};
use scenes::dataset::WriteMode;
use scenes::sensor::SensorModel;

use grasper::method::MethodRegistry;
use splat::{Backend, BackendChoice};

use crate::config::{BenchConfig, ConfigFile, Shard, set_ablations};
use crate::run::{
    COMPARE_FILE, CONFIG_FILE, OutMode, REPORT_FILE, RESULTS_FILE, RunOptions, TABLES_FILE, merge,
    rewrite_report, run_benchmark, run_hash, table_stages,
};
use crate::scenes_cmd::{
    Resolution, ScenesOptions, inspect, progress_bar, run_scenes, sensor_config,
};

/// ggbench: a simulation-backed benchmark of GaussianGrasper.
///
/// Without a subcommand, same as `bench run --preset paper`, written to
/// `results/run-<unix seconds>/`.
#[derive(Debug, Parser)]
#[command(name = "bench", version, about)]
pub struct Cli {
    /// What to do (default: the whole benchmark on the paper preset).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// Folder the default run writes under.
pub const RESULTS_DIR: &str = "results";

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the benchmark on a preset (what bare `bench` does).
    ///
    /// Per scene: capture every view (dataset in OUT/scenes/), the simulated 2D models, then
    /// the registered stages of Tables I-III; writes OUT/per_scene/SCENE.json atomically, then
    /// aggregates OUT/results.json (schema ggbench-results/v1, see the README), OUT/tables.md
    /// and OUT/report.html. Resumes an interrupted run with the same configuration.
    Run(RunArgs),
    /// Render every scene of a preset as RGB-D dataset folders.
    ///
    /// Writes DIR/SCENE/ (one folder per scene) with scene.json, cameras.json and rgb/, depth/ (16-bit mm,
    /// 0 = invalid), gt_depth/ (16-bit, 0.1 mm), instance/ (16-bit ids, 0 = table) and
    /// normal/ (8-bit, (n + 1) / 2 of the world normal) PNGs for 16 scan, 5 update and
    /// 6 eval views, then DIR/scenes.json. Each scene folder appears only when complete.
    Scenes(ScenesArgs),
    /// Validate scene folders written by `bench scenes` and describe each in one line.
    ///
    /// DIR is one scene folder (with cameras.json) or an output folder of `bench scenes`
    /// (with scenes.json). Every file is checked: missing files, bad JSON, corrupt PNGs,
    /// wrong bit depth or size, view count mismatches, unknown instance ids.
    Inspect {
        /// Scene folder or `bench scenes` output folder.
        #[arg(value_name = "DIR")]
        dir: PathBuf,
    },
    /// Build one Gaussian field from a captured scene folder (`bench scenes` output) and write
    /// it as a 3DGS PLY (with `f_latent_*` properties when features are trained).
    ///
    /// Geometry from the 16 scan views (depth init, colour + depth + normal losses), then the
    /// chosen features on the frozen geometry, supervised by the simulated 2D models. A folder
    /// with a missing view or mismatched image sizes is refused, naming it.
    Reconstruct {
        /// Captured scene folder (with cameras.json).
        #[arg(long, value_name = "DIR")]
        dataset: PathBuf,
        /// Output PLY file (written atomically).
        #[arg(long, value_name = "FIELD.ply")]
        out: PathBuf,
        /// Features to train: ours (EFD, 32-d latents), lerf, or none (geometry only).
        #[arg(long, default_value = "ours", value_parser = ["ours", "lerf", "none"])]
        features: String,
        /// Seed of the 2D models and the training.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Rasterizer backend: auto (the GPU backend where built in and found, else the CPU),
        /// cpu or wgpu.
        #[arg(long, default_value = "auto", value_parser = ["auto", "cpu", "wgpu"])]
        backend: String,
    },
    /// Print the registry: methods per table, ablations and presets, with descriptions.
    List,
    /// Compare a run against a baseline, record by record (see results/README.md): checks
    /// schema, preset, seed, config_hash, views, resolution and methods first; exits 0 with
    /// no regression, 1 on a regression, 2 when the inputs are refused.
    Compare(crate::compare_cmd::CompareArgs),
    /// Measure what the protocol's parts cost on this machine (medians over repeats, CPU time
    /// beside wall time): rasterizer throughput per backend and channel set, one geometry and
    /// one feature iteration at the preset's settings, one scene reconstructed, the query and
    /// its per-camera cache, a Table II trial per engine, the 5-view update, and every Table I
    /// method's training arrays and process peak memory; writes OUT/perf.json and OUT/perf.md
    /// with --out (`bench compare` compares two perf.json files).
    Perf(crate::perf::PerfArgs),
    /// `bench run` with the run flags, then this process's peak resident set and CPU time
    /// written to `--usage FILE` (the child processes of `bench perf`).
    #[command(hide = true)]
    PerfChild {
        /// Where the usage goes (JSON).
        #[arg(long, value_name = "FILE")]
        usage: PathBuf,
        /// The run.
        #[command(flatten)]
        run: RunArgs,
    },
    /// Run one `bench run` per point of a grid over one or two run parameters, every point
    /// on the same scenes and seeds (paired), and plot each table's headline metrics against
    /// them.
    ///
    /// `--vary KEY=V1,V2,...` (once or twice; or `vary = ["KEY=V1,..."]` in a `[sweep]`
    /// section of --config) with KEY one of: views (integers in 1..=16), sensor_noise_scale
    /// (0 = ideal sensor, 1 = D455, up to 8), model_error_scale (0 = ideal 2D models, 1 =
    /// the documented errors, up to 4), clutter (0..1), theta_thre_deg (the normal filter's
    /// threshold, (0, 180]). Every other flag is `bench run`'s and applies to every point.
    /// Writes OUT/points/POINT/ (a run folder per point), then OUT/sweep.json, OUT/sweep.md
    /// and OUT/sweep.html. A rerun resumes: finished points and scenes are not recomputed.
    /// `--shard I/N` runs the jobs (points x scenes, j = point * scenes + scene) with j mod N
    /// = I - 1 into OUT/jobs/; `--plan` prints one command per job and the collecting
    /// command; `--collect DIR...` assembles the jobs' folders into OUT (default: the first
    /// DIR).
    Sweep(SweepArgs),
    /// Combine the folders of `bench run --shard I/N` runs (same configuration) into one
    /// results folder and aggregate it; for folders of `bench sweep --shard`, the same as
    /// `bench sweep --collect SHARD_DIR... --out OUT`.
    Merge {
        /// Output folder (new or empty).
        #[arg(value_name = "OUT")]
        out: PathBuf,
        /// Shard run folders.
        #[arg(value_name = "SHARD_DIR", required = true)]
        shards: Vec<PathBuf>,
    },
}

/// Arguments of `bench sweep`.
#[derive(Debug, Args, Clone, Default, PartialEq, Eq)]
pub struct SweepArgs {
    /// A swept key and its values, KEY=V1,V2,... (at most two --vary; see the command's help
    /// for the keys and their ranges).
    #[arg(long = "vary", value_name = "KEY=V1,V2,...")]
    pub vary: Vec<String>,
    /// Print one command per job (points x scenes: the same arguments with --shard J/T) and
    /// the command that collects them, then exit without running anything.
    #[arg(long, conflicts_with = "collect")]
    pub plan: bool,
    /// Assemble the sweep folders of sharded jobs (the same plan) into --out (default: the
    /// first folder) and write sweep.json, sweep.md and sweep.html; runs nothing.
    #[arg(long, value_name = "DIR", num_args = 1..)]
    pub collect: Vec<PathBuf>,
    /// The run every point starts from.
    #[command(flatten)]
    pub run: RunArgs,
}

/// Sensor model names on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SensorArg {
    /// No noise, no dropouts, exact depth.
    Ideal,
    /// RealSense D455-like noise and dropouts.
    D455,
}

impl From<SensorArg> for SensorModel {
    fn from(s: SensorArg) -> Self {
        match s {
            SensorArg::Ideal => Self::Ideal,
            SensorArg::D455 => Self::D455,
        }
    }
}

/// Arguments of `bench scenes`.
#[derive(Debug, Args)]
pub struct ScenesArgs {
    /// Scene preset: paper (10 scenes), quick (3) or smoke (1).
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Output folder; refused if it exists and is not empty, unless --force.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Run seed for scene generation, camera jitter and sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image size WIDTHxHEIGHT; the D455 640x480 intrinsics are scaled to it.
    #[arg(long, value_name = "WxH", default_value = "640x480")]
    pub resolution: Resolution,
    /// Sensor model.
    #[arg(long, value_enum, default_value_t = SensorArg::D455)]
    pub sensor: SensorArg,
    /// Sensor configuration file (TOML, or JSON if it ends in .json) with any fields of
    /// scenes::sensor::SensorConfig; missing fields take the D455 defaults. Replaces --sensor.
    #[arg(long, value_name = "FILE", conflicts_with = "sensor")]
    pub sensor_config: Option<PathBuf>,
    /// Overwrite scene folders in an existing non-empty output folder.
    #[arg(long)]
    pub force: bool,
}

impl ScenesArgs {
    /// Resolves the arguments (reads the sensor config file).
    pub fn options(&self) -> anyhow::Result<ScenesOptions> {
        Ok(ScenesOptions {
            preset: self.preset.clone(),
            out: self.out.clone(),
            seed: self.seed,
            resolution: self.resolution,
            sensor: sensor_config(self.sensor.into(), self.sensor_config.as_deref())?,
            mode: if self.force {
                WriteMode::Replace
            } else {
                WriteMode::CreateNew
            },
        })
    }
}

/// Arguments of `bench run` (bare `bench` uses the defaults). Precedence: defaults, then
/// `--config FILE`, then the flags.
#[derive(Debug, Args, Clone, Default, PartialEq, Eq)]
pub struct RunArgs {
    /// Scene preset: paper (10 scenes), quick (3) or smoke (1) [default: paper]. quick and smoke
    /// capture at 320x240 and run one grasp trial per object; every preset trains each field
    /// to its plateau (`bench list` shows each preset's capture, training resolution and
    /// trials); --config and flags override it.
    #[arg(long)]
    pub preset: Option<String>,
    /// Run seed for scene generation, camera jitter, sensor noise and 2D-model errors [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Only these scenes of the preset, by name (comma-separated) [default: all].
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub scenes: Option<Vec<String>>,
    /// Scan views the stages use (the first N of 16), 1..=16 [default: 16].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=16))]
    pub views: Option<u32>,
    /// Image size WIDTHxHEIGHT; the D455 640x480 intrinsics are scaled to it [default: the
    /// preset's: 640x480 for paper, 320x240 for quick and smoke].
    #[arg(long, value_name = "WxH")]
    pub resolution: Option<Resolution>,
    /// Method ids (comma-separated; see `bench list`) [default: every method of the tables].
    #[arg(long, value_name = "M,...", value_delimiter = ',')]
    pub methods: Option<Vec<String>>,
    /// Tables to produce (comma-separated numbers) [default: 1,2,3].
    #[arg(long, value_name = "1,2,3", value_delimiter = ',')]
    pub tables: Option<Vec<String>>,
    /// Components to switch off (comma-separated; see `bench list`) [default: none].
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    pub ablate: Option<Vec<String>>,
    /// Configuration file (TOML) with any run parameter; unknown keys are refused.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Threads of the global rayon pool (default: one per CPU). Results do not depend on it.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    pub threads: Option<u16>,
    /// Output folder (default results/run-UNIX_SECONDS). An existing run folder with the same
    /// configuration is resumed; anything else is refused unless --force.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Delete the run files in the output folder and start over.
    #[arg(long)]
    pub force: bool,
    /// Run only the scenes at preset positions p with p mod N = I - 1 (cluster job arrays;
    /// combine the folders with `bench merge`).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Sensor model [default: d455]; a `[sensor]` table in --config overrides it.
    #[arg(long, value_enum)]
    pub sensor: Option<SensorArg>,
    /// Rasterizer backend: auto (the GPU backend where one is built in and found, else the
    /// CPU), cpu or wgpu [default: auto].
    #[arg(long, value_parser = ["auto", "cpu", "wgpu"])]
    pub backend: Option<String>,
    /// When the wgpu device is lost or out of memory: fail (the field or stage that hit it
    /// fails on that scene, with the reason recorded, and the scene goes on; after a loss the
    /// later scenes are left unfinished, for a rerun) or cpu (redo the call on the CPU
    /// rasterizer and render the rest of the run there) [default: fail].
    #[arg(long, value_parser = ["fail", "cpu"])]
    pub device_failure: Option<String>,
    /// Physics engine of the grasp trials: rapier, mujoco, or both (every Table II trial in
    /// both engines from the identical plan, with an agreement table) [default: rapier].
    /// mujoco and both need a build with `--features mujoco` (see the README).
    #[arg(long, value_parser = ["rapier", "mujoco", "both"])]
    pub physics: Option<String>,
    /// Baseline results.json (or run folder) of the same preset, seed and configuration:
    /// checked before the run, then compared with it (paired, as `bench compare`) into
    /// OUT/compare.md and a section of OUT/report.html. The exit status stays the run's; gate
    /// with `bench compare`.
    #[arg(long, value_name = "FILE")]
    pub baseline: Option<PathBuf>,
    /// Embed every image of OUT/report.html as a data URI: one file that shows everything on
    /// its own (default: relative links to OUT/figures/, a smaller page).
    #[arg(long)]
    pub self_contained: bool,
    /// Write each scene's trained fields (geometry and every field method's features) as 3DGS
    /// PLY files under OUT/fields/SCENE/, readable by standard splat viewers and plyfile, and
    /// list them in results.json (`fields`).
    #[arg(long)]
    pub save_fields: bool,
}

impl RunArgs {
    /// [`Self::options_with`] the built-in methods.
    pub fn options(&self, now_secs: u64) -> anyhow::Result<(RunOptions, Option<u16>)> {
        self.options_with(now_secs, &MethodRegistry::builtin())
    }

    /// Resolves the arguments over the defaults and the config file against `registry`; the
    /// default output folder is named after `now_secs`. Returns the options and the thread
    /// count asked for.
    pub fn options_with(
        &self,
        now_secs: u64,
        registry: &MethodRegistry,
    ) -> anyhow::Result<(RunOptions, Option<u16>)> {
        let file = self.config.as_deref().map(ConfigFile::read).transpose()?;
        if let (Some(path), Some(f)) = (&self.config, &file)
            && f.sweep.is_some()
        {
            anyhow::bail!(
                "config file {}: the [sweep] section is read by bench sweep, not bench run",
                path.display()
            );
        }
        self.options_from(file.as_ref(), now_secs, registry)
    }

    /// [`Self::options_with`] over the config file already read (`file`, from `--config`); a
    /// `[sweep]` section in it is left to the caller (`bench sweep` reads it).
    fn options_from(
        &self,
        file: Option<&ConfigFile>,
        now_secs: u64,
        registry: &MethodRegistry,
    ) -> anyhow::Result<(RunOptions, Option<u16>)> {
        // The preset (flag, else file, else the default) decides the budget the file and the
        // flags then override.
        let preset = self
            .preset
            .clone()
            .or_else(|| file.and_then(|f| f.preset.clone()))
            .unwrap_or_else(|| crate::config::DEFAULT_PRESET.to_owned());
        let mut c = BenchConfig::for_preset(&preset);
        let mut threads = None;
        if let (Some(path), Some(file)) = (&self.config, file) {
            file.apply(&mut c)
                .with_context(|| format!("config file {}", path.display()))?;
            threads = file.threads;
        }
        c.preset = preset;
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = &self.scenes {
            c.scenes = v.clone();
        }
        if let Some(v) = self.views {
            c.views = v;
        }
        if let Some(v) = self.resolution {
            c.resolution = v;
        }
        if let Some(v) = &self.methods {
            c.methods = v.clone();
        }
        if let Some(v) = &self.tables {
            c.tables = v
                .iter()
                .map(|t| crate::registry::parse_table(t))
                .collect::<anyhow::Result<_>>()?;
        }
        if let Some(v) = &self.ablate {
            set_ablations(&mut c, v)?;
        }
        if let Some(v) = self.sensor {
            c.sensor = SensorModel::from(v).config();
        }
        if let Some(v) = &self.backend {
            c.backend = BackendChoice::from_name(v)?;
        }
        if let Some(v) = &self.device_failure {
            c.device_failure = splat::DeviceFailure::from_name(v)?;
        }
        if let Some(v) = &self.physics {
            c.physics = crate::config::PhysicsChoice::from_name(v)?;
        }
        threads = self.threads.or(threads);
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(RESULTS_DIR).join(format!("run-{now_secs}")));
        Ok((
            RunOptions {
                config: c.resolve_with(registry)?,
                registry: registry.clone(),
                out,
                shard: self.shard,
                mode: if self.force {
                    OutMode::StartOver
                } else {
                    OutMode::Resume
                },
                outputs: crate::run::RunOutputs {
                    report_images: if self.self_contained {
                        crate::results::ReportImages::Embedded
                    } else {
                        crate::results::ReportImages::Linked
                    },
                    field_files: if self.save_fields {
                        crate::run::FieldFiles::Ply
                    } else {
                        crate::run::FieldFiles::None
                    },
                },
            },
            threads,
        ))
    }
}

/// Runs `bench run` (or bare `bench`) with the methods of `registry`: sizes the global rayon
/// pool, runs the pipeline with the registered stages and prints where the results are.
pub fn run_command(args: &RunArgs, registry: &MethodRegistry) -> anyhow::Result<()> {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or_default();
    let (opts, threads) = args.options_with(secs, registry)?;
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()
            .context("cannot size the thread pool")?;
    }
    let stages = table_stages();
    if args.baseline.is_some() && opts.shard.is_some() {
        return Err(crate::compare_cmd::Refused(
            "--baseline compares a whole run; a shard has only some of its scenes (merge the \
             shards with `bench merge`, then `bench compare`)"
                .into(),
        )
        .into());
    }
    let baseline = match &args.baseline {
        Some(path) => Some(crate::compare_cmd::baseline_for_run(
            path,
            &opts.config.preset,
            opts.config.seed,
            &run_hash(&opts.config, &stages)?,
        )?),
        None => None,
    };
    let summary = run_benchmark(&opts, &stages, &indicatif::MultiProgress::new())?;
    let r = &summary.results;
    if let Some(base) = &baseline {
        // The run is done and written: a comparison that fails is reported, not the run's
        // failure.
        let shown = base.path.display().to_string();
        let compared = crate::compare_cmd::compare_with_baseline(base, &opts.out).and_then(|c| {
            crate::capture::write_atomic(&opts.out.join(COMPARE_FILE), c.markdown.as_bytes())?;
            rewrite_report(&opts.out, r, (&shown, &c.html))?;
            Ok(c)
        });
        match compared {
            Ok(c) => eprintln!(
                "against baseline {shown}: {} (written to {COMPARE_FILE} and {REPORT_FILE})",
                if c.regressions.is_empty() {
                    "no regression".to_owned()
                } else {
                    format!(
                        "{} regressions: {}",
                        c.regressions.len(),
                        c.regressions.join(", ")
                    )
                }
            ),
            Err(e) => eprintln!(
                "warning: the run is complete, but comparing it with baseline {shown} failed: {}",
                error_line(&e)
            ),
        }
    }
    eprintln!(
        "{} scenes computed, {} resumed; wrote {CONFIG_FILE}, {RESULTS_FILE}, {TABLES_FILE} and \
         {REPORT_FILE} to {}; tables not built: {}",
        summary.computed.len(),
        summary.skipped.len(),
        opts.out.display(),
        if r.stages_not_built.is_empty() {
            "none".to_owned()
        } else {
            r.stages_not_built.join(", ")
        },
    );
    print!(
        "{}",
        crate::summary::run_summary(r, &opts.out, summary.computed.len(), summary.skipped.len())
    );
    Ok(())
}

/// Runs `bench sweep` with the methods of `registry` (see [`Command::Sweep`]); `argv` is the
/// command line, for `--plan`'s job commands.
pub fn sweep_command(
    args: &SweepArgs,
    registry: &MethodRegistry,
    argv: &[String],
) -> anyhow::Result<()> {
    if let Some(first) = args.collect.first() {
        let out = args.run.out.clone().unwrap_or_else(|| first.clone());
        let results = crate::sweep::collect(&out, &args.collect)?;
        print_sweep(&out, &results);
        return Ok(());
    }
    if args.run.baseline.is_some() {
        return Err(crate::compare_cmd::Refused(
            "--baseline compares one run; a sweep runs many (compare a point's folder under \
             OUT/points/ with `bench compare`)"
                .into(),
        )
        .into());
    }
    let Some(out) = args.run.out.clone() else {
        anyhow::bail!("bench sweep needs --out DIR (the sweep folder)");
    };
    let file = args
        .run
        .config
        .as_deref()
        .map(ConfigFile::read)
        .transpose()?;
    let vary = match (&file, args.vary.is_empty()) {
        (Some(ConfigFile { sweep: Some(s), .. }), true) => s.vary.clone(),
        _ => args.vary.clone(),
    };
    let axes = crate::sweep_plan::parse_axes(&vary)?;
    let (opts, threads) = args.run.options_from(file.as_ref(), 0, registry)?;
    let req = crate::sweep::SweepRequest {
        base: RunOptions { out, ..opts },
        axes,
    };
    if args.plan {
        let (plan, _) = crate::sweep::plan(&req)?;
        for line in crate::sweep::plan_lines(&plan, argv, &req.base.out) {
            println!("{line}");
        }
        return Ok(());
    }
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()
            .context("cannot size the thread pool")?;
    }
    let summary = crate::sweep::run_sweep(&req, &indicatif::MultiProgress::new())?;
    for (label, computed, resumed) in &summary.runs {
        eprintln!("{label}: {computed} scenes computed, {resumed} resumed");
    }
    if let Some(results) = &summary.results {
        print_sweep(&req.base.out, results);
    } else {
        eprintln!(
            "shard done; when every job has run, assemble them with `bench sweep --collect {}`",
            req.base.out.display()
        );
    }
    Ok(())
}

/// Prints where a finished sweep's files are and one line per point.
fn print_sweep(out: &Path, s: &crate::sweep_report::SweepResults) {
    eprintln!(
        "wrote {}, {} and {} to {}",
        crate::sweep_report::SWEEP_JSON,
        crate::sweep_report::SWEEP_MD,
        crate::sweep_report::SWEEP_HTML,
        out.display()
    );
    for line in crate::sweep_report::summary_lines(s) {
        println!("{line}");
    }
}

/// The whole `bench` program over `std::env::args_os` with the methods of `registry`: parse
/// (one line and exit code 2 for a bad command line or a non-UTF-8 argument; `--help` and
/// `--version` print and succeed), run, print `error: ...` and exit 1 on failure (2 for input
/// `bench compare` refuses). `bench` itself is
/// `main(&MethodRegistry::builtin())`; a program with its own methods registers them first.
pub fn main(registry: &MethodRegistry) -> std::process::ExitCode {
    let argv = match crate::argv::utf8_args(std::env::args_os()) {
        Ok(argv) => argv,
        Err(line) => {
            eprintln!("error: {line}");
            return std::process::ExitCode::from(2);
        }
    };
    let cli = match Cli::try_parse_from(&argv) {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help, --version.
            let _ = e.print();
            return std::process::ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("{}", one_line_error(&e, &argv));
            return std::process::ExitCode::from(2);
        }
    };
    match run_with(&cli, registry) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_line(&e));
            if e.is::<crate::compare_cmd::Refused>() {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}

/// An error and its causes in one line (`a: b: c`), each message once: a cause whose text
/// the message before it already ends with (an error that prints its source) is skipped.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    let mut last = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !last.is_empty() && last.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line += ": ";
        }
        line += &text;
        last = text;
    }
    line
}

/// Runs a parsed command line with the built-in methods.
pub fn run(cli: &Cli) -> anyhow::Result<()> {
    run_with(cli, &MethodRegistry::builtin())
}

/// Runs a parsed command line with the methods of `registry` (the built-in ones plus any a
/// program registered: `bench list`, `--methods` and every table see them).
pub fn run_with(cli: &Cli, registry: &MethodRegistry) -> anyhow::Result<()> {
    match &cli.command {
        Some(Command::Scenes(args)) => scenes(&args.options()?),
        Some(Command::Inspect { dir }) => {
            for line in inspect(dir)? {
                println!("{line}");
            }
            Ok(())
        }
        Some(Command::Run(args)) => run_command(args, registry),
        Some(Command::List) => {
            print!(
                "{}",
                crate::registry::list_text(registry, &BenchConfig::budget_line)
            );
            Ok(())
        }
        Some(Command::Reconstruct {
            dataset,
            out,
            features,
            seed,
            backend,
        }) => reconstruct_command(dataset, out, features, *seed, backend),
        Some(Command::Compare(args)) => crate::compare_cmd::compare_command(args),
        Some(Command::Perf(args)) => crate::perf::perf_command(args),
        Some(Command::PerfChild { usage, run }) => {
            run_command(run, registry)?;
            crate::run::write_json(usage, &crate::perf::own_usage())
        }
        Some(Command::Sweep(args)) => {
            let argv: Vec<String> = std::env::args_os()
                .map(|a| a.to_string_lossy().into_owned())
                .collect();
            sweep_command(args, registry, &argv)
        }
        Some(Command::Merge { out, shards }) => {
            if shards
                .iter()
                .any(|d| d.join(crate::sweep_plan::PLAN_FILE).exists())
            {
                let results = crate::sweep::collect(out, shards)?;
                print_sweep(out, &results);
                return Ok(());
            }
            let r = merge(out, shards)?;
            eprintln!(
                "merged {} shards, {} scenes into {}",
                shards.len(),
                r.scenes.len(),
                out.display()
            );
            Ok(())
        }
        None => run_command(&RunArgs::default(), registry),
    }
}

/// One line for a command-line error: clap's first line, and for an unknown flag the valid
/// flags of the (sub)command.
pub fn one_line_error(err: &clap::Error, argv: &[String]) -> String {
    use clap::CommandFactory as _;
    let first = err
        .to_string()
        .lines()
        .next()
        .unwrap_or_default()
        .trim()
        .to_owned();
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    if err.kind() == ErrorKind::InvalidValue
        && let Some(ContextValue::Strings(valid)) = err.get(ContextKind::ValidValue)
        && !first.contains("possible values")
    {
        return format!("{first}; valid values: {}", valid.join(", "));
    }
    if !matches!(
        err.kind(),
        ErrorKind::UnknownArgument | ErrorKind::InvalidSubcommand
    ) {
        return first;
    }
    let root = Cli::command();
    let sub = argv
        .get(1)
        .and_then(|name| root.get_subcommands().find(|c| c.get_name() == name));
    let cmd = sub.unwrap_or(&root);
    let mut flags: Vec<String> = cmd
        .get_arguments()
        .filter_map(|a| a.get_long().map(|l| format!("--{l}")))
        .collect();
    flags.push("--help".into());
    let subs: Vec<&str> = cmd.get_subcommands().map(|c| c.get_name()).collect();
    let mut line = format!(
        "{first}; valid flags of `{}`: {}",
        cmd.get_name(),
        flags.join(", ")
    );
    if !subs.is_empty() {
        line += &format!("; subcommands: {}", subs.join(", "));
    }
    line
}

fn scenes(opts: &ScenesOptions) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let names = run_scenes(opts, &progress_bar())?;
    eprintln!(
        "wrote {} scenes to {} in {:.1} s",
        names.len(),
        opts.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `bench reconstruct --out FILE` is checked before training: not a folder, not a dangling
/// link, its folder exists.
pub fn check_reconstruct_out(out: &Path) -> anyhow::Result<()> {
    crate::capture::refuse_dangling_link(out)?;
    if out.is_dir() {
        anyhow::bail!(
            "--out {} is a folder; bench reconstruct writes one PLY file (e.g. {})",
            out.display(),
            out.join("field.ply").display()
        );
    }
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        anyhow::bail!(
            "--out {}: folder {} does not exist",
            out.display(),
            parent.display()
        );
    }
    Ok(())
}

/// `bench reconstruct`: one field from a captured folder, written as PLY.
fn reconstruct_command(
    dataset: &Path,
    out: &Path,
    features: &str,
    seed: u64,
    backend: &str,
) -> anyhow::Result<()> {
    check_reconstruct_out(out)?;
    let backend = Backend::select(BackendChoice::from_name(backend)?)?;
    use grasper::features::FeatureVariant;
    let config = grasper::dataset::ReconstructConfig {
        variant: match features {
            "ours" => Some(FeatureVariant::Ours),
            "lerf" => Some(FeatureVariant::Lerf),
            _ => None,
        },
        seed,
        ..grasper::dataset::ReconstructConfig::default()
    };
    let started = std::time::Instant::now();
    let field = grasper::dataset::reconstruct_dataset(dataset, &config, &backend)
        .with_context(|| format!("reconstructing {}", dataset.display()))?;
    let bytes = splat::ply::to_bytes(&field)
        .with_context(|| format!("encoding the field for {}", out.display()))?;
    crate::capture::write_atomic(out, &bytes)?;
    eprintln!(
        "wrote {} ({} Gaussians, latent dimension {}) in {:.1} s",
        out.display(),
        field.len(),
        field.latent_dim,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
