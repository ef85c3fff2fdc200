//! `bench compare BASELINE NEW`: comparability checks, then the paired comparison of
//! [`metrics::compare`], a markdown report on stdout and optionally an HTML page.
//!
//! Order of the checks: each file (or run folder, for its `results.json`) must carry exactly
//! the schema this build writes ([`RESULTS_SCHEMA`]) and every section the comparison reads;
//! then preset, seed and `config_hash` (from `results.json`) and views, resolution and
//! methods (from the `config.json` beside it, when both runs have one with the same
//! `config_hash` as their results) must agree. A mismatch is refused, listing what differs,
//! unless `--allow-mismatch`; then the list heads the report.
//!
//! Exit status (see `main.rs`): 0 no regression, 1 a regression, 2 refused (unreadable or
//! incomparable input, or a command-line error).

use std::io::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use metrics::compare::{CompareConfig, Mode, RunRecords};
use metrics::{Table1Row, Table2Row, Table3Row, Tables};
use serde::Deserialize;
use serde_json::Value;

use crate::run::{CONFIG_FILE, Detail, RESULTS_FILE, RESULTS_SCHEMA};
use crate::scenes_cmd::write_atomic;

/// Arguments of `bench compare`.
#[derive(Debug, Args, Clone, PartialEq, Eq)]
pub struct CompareArgs {
    /// Baseline results.json, or a run folder (its results.json is read).
    #[arg(value_name = "BASELINE")]
    pub baseline: PathBuf,
    /// New results.json, or a run folder.
    #[arg(value_name = "NEW")]
    pub results: PathBuf,
    /// Any difference of a compared value (records, table rows; wall times excluded) is a
    /// regression: for two runs of the same seed and configuration.
    #[arg(long)]
    pub exact: bool,
    /// Compare even when preset, seed, config_hash, views, resolution or methods differ
    /// (the differences head the report).
    #[arg(long)]
    pub allow_mismatch: bool,
    /// Also write the comparison as a self-contained HTML page (atomically).
    #[arg(long, value_name = "OUT.html")]
    pub html: Option<PathBuf>,
}

/// A refusal to compare (bad or incomparable input): `bench` exits with status 2.
#[derive(Debug)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

/// The sections of `results.json` the comparison reads (every one required).
#[derive(Deserialize)]
struct ResultsView {
    config_hash: String,
    preset: String,
    seed: u64,
    table1: Vec<Table1Row>,
    table2: Vec<Table2Row>,
    table3: Vec<Table3Row>,
    detail: Detail,
}

/// One side of a comparison.
pub struct RunFile {
    /// The results file read.
    pub path: PathBuf,
    /// Preset, seed and config_hash, as `(name, value)`.
    identity: Vec<(&'static str, String)>,
    /// Views, resolution and methods from config.json, when it is there and matches.
    config: Option<ConfigFields>,
    /// Why `config` is absent.
    config_note: Option<String>,
    /// Tables and records.
    pub records: RunRecords,
}

/// Reads a results file (or a run folder's `results.json`) and the `config.json` beside it.
pub fn read_run(path: &Path) -> Result<RunFile, Refused> {
    let file = if path.is_dir() {
        let f = path.join(RESULTS_FILE);
        if !f.is_file() {
            return Err(Refused(format!(
                "{} is a folder without {RESULTS_FILE}; not a run folder",
                path.display()
            )));
        }
        f
    } else {
        path.to_owned()
    };
    let shown = file.display().to_string();
    let text =
        std::fs::read_to_string(&file).map_err(|e| Refused(format!("cannot read {shown}: {e}")))?;
    let value: Value = serde_json::from_str(&text)
        .map_err(|e| Refused(format!("{shown}: not a ggbench results file: {e}")))?;
    match value.get("schema") {
        Some(Value::String(s)) if s == RESULTS_SCHEMA => {}
        Some(s) => {
            return Err(Refused(format!(
                "{shown}: schema {s} is not {RESULTS_SCHEMA:?}, the schema this build writes; refusing to compare"
            )));
        }
        None => {
            return Err(Refused(format!(
                "{shown}: not a ggbench results file: no `schema` field"
            )));
        }
    }
    let v: ResultsView = serde_json::from_value(value)
        .map_err(|e| Refused(format!("{shown}: not a ggbench results file: {e}")))?;
    let identity = vec![
        ("preset", v.preset.clone()),
        ("seed", v.seed.to_string()),
        ("config_hash", v.config_hash.clone()),
    ];
    let (config, config_note) = read_config_beside(&file, &v.config_hash);
    Ok(RunFile {
        path: file,
        identity,
        config,
        config_note,
        records: RunRecords {
            tables: Tables {
                table1: v.table1,
                table2: v.table2,
                table3: v.table3,
            },
            query_records: v.detail.query_records,
            method_costs: v.detail.method_costs,
            trial_records: v.detail.trial_records,
            update_records: v.detail.update_records,
        },
    })
}

/// `(name, value)` of the config.json fields checked.
type ConfigFields = Vec<(&'static str, String)>;

/// Views, resolution and methods of the `config.json` beside `results`, if it belongs to
/// the same run (same `config_hash`); else why not.
fn read_config_beside(results: &Path, hash: &str) -> (Option<ConfigFields>, Option<String>) {
    let path = results.with_file_name(CONFIG_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return (
            None,
            Some(format!(
                "views, resolution and methods not checked for {}: no {CONFIG_FILE} beside it (config_hash covers them)",
                results.display()
            )),
        );
    };
    let v: Value = match serde_json::from_str(&text) {
        Ok(v) => v,
        Err(e) => return (None, Some(format!("{} is ignored: {e}", path.display()))),
    };
    if v["config_hash"].as_str() != Some(hash) {
        return (
            None,
            Some(format!(
                "{} is ignored: its config_hash is not the results' {hash}",
                path.display()
            )),
        );
    }
    let c = &v["config"];
    let res = &c["resolution"];
    let fields = vec![
        ("views", c["views"].to_string()),
        (
            "resolution",
            match (res["width"].as_u64(), res["height"].as_u64()) {
                (Some(w), Some(h)) => format!("{w}x{h}"),
                _ => res.to_string(),
            },
        ),
        (
            "methods",
            c["methods"].as_array().map_or_else(
                || c["methods"].to_string(),
                |a| {
                    a.iter()
                        .map(|m| m.as_str().map_or_else(|| m.to_string(), str::to_owned))
                        .collect::<Vec<_>>()
                        .join(",")
                },
            ),
        ),
    ];
    (Some(fields), None)
}

/// What differs between two runs' identities (`name: baseline vs new`), and notes on what
/// could not be checked.
pub fn mismatches(base: &RunFile, now: &RunFile) -> (Vec<String>, Vec<String>) {
    let mut differ = Vec::new();
    let pairs = base.identity.iter().zip(&now.identity);
    let config = match (&base.config, &now.config) {
        (Some(b), Some(n)) => b.iter().zip(n).collect::<Vec<_>>(),
        _ => Vec::new(),
    };
    for ((name, b), (_, n)) in pairs.chain(config) {
        if b != n {
            differ.push(format!("{name}: {b} vs {n}"));
        }
    }
    let notes = [&base.config_note, &now.config_note]
        .into_iter()
        .flatten()
        .cloned()
        .collect();
    (differ, notes)
}

/// `bench run --baseline FILE`: the baseline, read and checked against the run about to
/// start (preset, seed and `config_hash`) before any scene is computed; a mismatch is refused
/// naming what differs.
pub fn baseline_for_run(
    path: &Path,
    preset: &str,
    seed: u64,
    config_hash: &str,
) -> Result<RunFile, Refused> {
    let base = read_run(path)?;
    let now = [
        ("preset", preset.to_owned()),
        ("seed", seed.to_string()),
        ("config_hash", config_hash.to_owned()),
    ];
    let differ: Vec<String> = base
        .identity
        .iter()
        .zip(&now)
        .filter(|(b, n)| b.1 != n.1)
        .map(|(b, n)| format!("{}: {} vs {}", b.0, b.1, n.1))
        .collect();
    if !differ.is_empty() {
        return Err(Refused(format!(
            "--baseline {}: not comparable with this run, they differ in {}; run without --baseline and use `bench compare --allow-mismatch` to compare anyway",
            base.path.display(),
            differ.join(", ")
        )));
    }
    Ok(base)
}

/// A finished run compared with its baseline (paired, [`CompareConfig::default`]).
pub struct BaselineComparison {
    /// The markdown report (as `bench compare` prints it).
    pub markdown: String,
    /// The same as an HTML section for the run's report.
    pub html: String,
    /// The regressions, one line each (empty: none).
    pub regressions: Vec<String>,
}

/// Compares the run folder `out` with `base` (checked by [`baseline_for_run`]).
pub fn compare_with_baseline(base: &RunFile, out: &Path) -> anyhow::Result<BaselineComparison> {
    let now = read_run(out)?;
    let (differ, notes) = mismatches(base, &now);
    if !differ.is_empty() {
        return Err(Refused(format!(
            "--baseline {}: not comparable with {}: they differ in {}",
            base.path.display(),
            now.path.display(),
            differ.join(", ")
        ))
        .into());
    }
    let c = metrics::compare(&base.records, &now.records, &CompareConfig::default())
        .map_err(|e| Refused(format!("cannot compare with the baseline: {e}")))?;
    let notes: Vec<String> = notes.iter().map(|n| format!("note: {n}")).collect();
    Ok(BaselineComparison {
        markdown: report_markdown(&report_title(base, &now), &notes, &c),
        html: c.html_section(&notes),
        regressions: c.regressions(),
    })
}

/// The title of the report comparing `now` with `base`.
fn report_title(base: &RunFile, now: &RunFile) -> String {
    format!(
        "Regression report: {} against baseline {}",
        now.path.display(),
        base.path.display()
    )
}

/// The markdown report: the title, the `head` lines (mismatches, notes) as a list, then the
/// comparison's table.
fn report_markdown(title: &str, head: &[String], c: &metrics::compare::Comparison) -> String {
    let mut text = format!("# {title}\n\n");
    for h in head {
        text += &format!("- {h}\n");
    }
    if !head.is_empty() {
        text += "\n";
    }
    text + &c.report()
}

/// `bench compare`: prints the report; a [`Refused`] error for bad or incomparable input, an
/// error naming the regressions otherwise.
pub fn compare_command(args: &CompareArgs) -> anyhow::Result<()> {
    let perf = (
        crate::perf::read_perf(&args.baseline).map_err(Refused)?,
        crate::perf::read_perf(&args.results).map_err(Refused)?,
    );
    match perf {
        (Some(base), Some(now)) => return compare_perf_command(args, &base, &now),
        (Some(_), None) | (None, Some(_)) => {
            return Err(Refused(format!(
                "one of {} and {} is a bench perf file and the other is not; refusing to compare",
                args.baseline.display(),
                args.results.display()
            ))
            .into());
        }
        (None, None) => {}
    }
    let base = read_run(&args.baseline)?;
    let now = read_run(&args.results)?;
    let (differ, notes) = mismatches(&base, &now);
    if !differ.is_empty() && !args.allow_mismatch {
        return Err(Refused(format!(
            "refusing to compare {} with baseline {}: they differ in {}; pass --allow-mismatch to compare anyway",
            now.path.display(),
            base.path.display(),
            differ.join(", ")
        ))
        .into());
    }
    let cfg = CompareConfig {
        mode: if args.exact {
            Mode::Exact
        } else {
            Mode::Paired
        },
        ..CompareConfig::default()
    };
    let c = metrics::compare(&base.records, &now.records, &cfg)
        .map_err(|e| Refused(format!("cannot compare: {e}")))?;
    let mut head: Vec<String> = differ
        .iter()
        .map(|d| format!("MISMATCH (compared anyway, --allow-mismatch): {d}"))
        .collect();
    head.extend(notes.iter().map(|n| format!("note: {n}")));
    let title = report_title(&base, &now);
    if let Some(html) = &args.html {
        write_atomic(html, c.html(&title, &head).as_bytes())?;
    }
    // A closed pipe (`| head`) ends the report, not the verdict.
    let mut stdout = std::io::stdout().lock();
    if let Err(e) = stdout
        .write_all(report_markdown(&title, &head, &c).as_bytes())
        .and_then(|()| stdout.flush())
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        return Err(anyhow::Error::new(e).context("cannot write the report to stdout"));
    }
    let r = c.regressions();
    if !r.is_empty() {
        anyhow::bail!(
            "{} regression{} against {}: {}",
            r.len(),
            if r.len() == 1 { "" } else { "s" },
            base.path.display(),
            r.join(", ")
        );
    }
    Ok(())
}

/// `bench compare` of two `perf.json` files: the time and memory tolerances of
/// [`metrics::compare::Tolerances`] ([`crate::perf::compare_perf`]); `--exact` does not apply
/// (times are never compared exactly).
fn compare_perf_command(
    args: &CompareArgs,
    base: &crate::perf::PerfReport,
    now: &crate::perf::PerfReport,
) -> anyhow::Result<()> {
    let c = crate::perf::compare_perf(base, now, &metrics::compare::Tolerances::default());
    if let Some(html) = &args.html {
        let page = format!(
            "<!doctype html><meta charset=\"utf-8\"><title>bench compare (perf)</title><pre>{}</pre>\n",
            crate::report::escape(&c.markdown)
        );
        write_atomic(html, page.as_bytes())?;
    }
    let mut stdout = std::io::stdout().lock();
    if let Err(e) = stdout
        .write_all(c.markdown.as_bytes())
        .and_then(|()| stdout.flush())
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        return Err(anyhow::Error::new(e).context("cannot write the report to stdout"));
    }
    if c.regressed {
        anyhow::bail!(
            "perf regression against {}: a time or memory value grew beyond its tolerance",
            args.baseline.display()
        );
    }
    Ok(())
}
