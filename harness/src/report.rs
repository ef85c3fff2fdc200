//! `tables.md` and `report.html` of a run, from its aggregated results.

use std::fmt::Write as _;
use std::path::Path;

use metrics::plots::{Bar, Series, bar_chart_svg, line_chart_svg, stacked_failures_svg};
use metrics::render::{table1_markdown, table2_markdown, table3_markdown};

use crate::registry::TableId;
use crate::results::FigureKind;
use crate::results::{ReportImages, RunConfig, RunResults};

/// Why a table has no rows: not requested, not built, or built but empty.
fn table_status(config: &RunConfig, t: TableId, rows: usize) -> Option<String> {
    if !config.config.tables.contains(&t) {
        Some(format!(
            "Table {} was not requested (`--tables`).",
            t.number()
        ))
    } else if !config.tables_built.contains(&t) {
        Some(format!(
            "Table {} is not built: no stage is registered for it in this build.",
            t.number()
        ))
    } else if rows == 0 {
        Some(format!(
            "Table {} has no rows: its stage produced no records (see failures).",
            t.number()
        ))
    } else {
        None
    }
}

/// The tables of a run as markdown sections (title, table or status line, notes).
/// One table of the report: its title, its markdown body, the note under it and, per row, the
/// method id with the registry's statement of what it is and how it differs from the original
/// system (recorded in `config.json`; rows without one are left out).
struct Section {
    title: String,
    body: String,
    note: &'static str,
    rows: Vec<(String, String)>,
}

fn table_sections(config: &RunConfig, r: &RunResults) -> Vec<Section> {
    let rows = |mut ids: Vec<&str>| -> Vec<(String, String)> {
        // A method with a row per physics engine is described once.
        let mut seen = std::collections::BTreeSet::new();
        ids.retain(|id| seen.insert(*id));
        ids.into_iter()
            .filter_map(|id| {
                let d = config.method_descriptions.get(id)?;
                Some((id.to_owned(), d.clone()))
            })
            .collect()
    };
    let row_statements = [
        rows(r.table1.iter().map(|x| x.method.as_str()).collect()),
        rows(r.table2.iter().map(|x| x.method.as_str()).collect()),
        rows(r.table3.iter().map(|x| x.method.as_str()).collect()),
    ];
    let sections = [
        (
            TableId::Table1,
            "Table I: open-vocabulary localisation",
            r.table1.len(),
            table1_markdown(&r.table1),
            "mIoU and localisation accuracy over every (query, eval view) record; 95% CI: \
             percentile cluster bootstrap over queries (B resamples as configured). Found: share of \
             records where some target pixel reaches the relevance threshold. Columns \
             marked paper are the paper's numbers (RA-L 2024, Table I), for reference.",
        ),
        (
            TableId::Table2,
            "Table II: language-guided grasping",
            r.table2.len(),
            table2_markdown(&r.table2),
            "Success: lifted at least 10 cm and held for 3 s. 95% CI: percentile bootstrap \
             over trials; Wilson score interval beside it. Paper column: the paper's Table II.",
        ),
        (
            TableId::Table3,
            "Table III: scene update",
            r.table3.len(),
            table3_markdown(&r.table3),
            "Time and memory of the 5-view update against full 16-view rebuilds; quality on the \
             eval views against a full reconstruction of the new scene. Paper columns: the \
             paper's Table III.",
        ),
    ];
    let mut sections: Vec<Section> = sections
        .into_iter()
        .zip(row_statements)
        .map(
            |((t, title, count, md, note), rows)| match table_status(config, t, count) {
                Some(status) => Section {
                    title: title.to_owned(),
                    body: status,
                    note: "",
                    rows: Vec::new(),
                },
                None => Section {
                    title: title.to_owned(),
                    body: md,
                    note,
                    rows,
                },
            },
        )
        .collect();
    if !r.physics_agreement.is_empty() {
        let agreement = [
            Section {
                title: "Table II: rapier against MuJoCo".to_owned(),
                body: metrics::agreement_markdown(&r.physics_agreement),
                note: "Every Table II trial executed in both engines from the identical plan \
                       (same proposal, arm path and object poses). Agreement: share of trials \
                       with the same outcome; Cohen's kappa of the success labels, 95% \
                       percentile bootstrap CI over trials. Each engine's success rate is its \
                       own row of Table II.",
                rows: Vec::new(),
            },
            Section {
                title: "Table II: trials the engines disagree on".to_owned(),
                body: metrics::disagreements_markdown(&r.physics_agreement),
                note: "",
                rows: Vec::new(),
            },
        ];
        let at = sections.len().min(2);
        sections.splice(at..at, agreement);
    }
    if let Some(body) = metrics::update_cross_check_markdown(&r.detail.update_records) {
        sections.push(Section {
            title: "Table III: its grasps replayed in MuJoCo".to_owned(),
            body,
            note: "The new scene comes from rapier's pick-and-place; the same pick-and-place \
                   (grasp and place target) and each row's second grasp (the proposal rapier \
                   executed) simulated again in MuJoCo.",
            rows: Vec::new(),
        });
    }
    sections
}

fn perception_markdown(config: &RunConfig, r: &RunResults) -> String {
    let mut s = format!(
        "Top-1: masks labelled with their object's type among the scene's names. Disagree: \
         same-object view pairs with different labels. Boundary IoU: band {} px, SAM + CLIP \
         map and LSeg-like map.\n\n\
         | scene | views | masks | top-1 | disagree | boundary IoU SAM | boundary IoU LSeg | s |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|\n",
        config.boundary_band_px
    );
    for row in r.perception.per_scene.iter().chain(&r.perception.overall) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1}% | {:.1}% | {:.3} | {:.3} | {:.1} |",
            row.scene,
            row.views,
            row.masks,
            100.0 * row.top1_accuracy,
            100.0 * row.cross_view_pair_disagreement,
            row.boundary_iou_sam,
            row.boundary_iou_lseg,
            row.seconds
        );
    }
    s
}

fn failures_markdown(r: &RunResults) -> String {
    let mut notes = String::new();
    for n in &r.backend_notes {
        let _ = writeln!(
            notes,
            "\nRasterizer device, {} ({}): {}",
            n.scene, n.stage, n.note
        );
    }
    if r.failures.is_empty() {
        return format!("No stage failed.\n{notes}");
    }
    let mut s = notes;
    if !s.is_empty() {
        s += "\n";
    }
    s += "| scene | stage | method | reason |\n|---|---|---|---|\n";
    for f in &r.failures {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            f.scene,
            f.stage,
            f.method.as_deref().unwrap_or("—"),
            f.reason.replace('|', "/")
        );
    }
    s
}

/// A training's table cell: its iterations, and whether it converged (`flag` when not).
fn fit_cell(f: &Option<metrics::Fit>, flag: &str) -> String {
    match f {
        Some(f) if f.converged => format!("{} (converged)", f.iterations),
        Some(f) => format!("{} {flag}", f.iterations),
        None => "—".into(),
    }
}

/// Per field method and scene: geometry and feature iterations, whether each converged, the
/// final losses and the geometry's eval-view errors; a field that stopped at its maximum
/// without converging is flagged.
fn training_markdown(r: &RunResults) -> String {
    let trained: Vec<_> = r
        .detail
        .method_costs
        .iter()
        .filter_map(|c| c.training.as_ref().map(|t| (c, t)))
        .collect();
    if trained.is_empty() {
        return "No field was trained.\n".into();
    }
    let fit = |f: &Option<metrics::Fit>| fit_cell(f, "**NOT CONVERGED**");
    let mut s = String::from(
        "| scene | method | geometry iterations | feature iterations | feature samples | \
         distill loss | PSNR (dB) | depth table+objects median / mean (mm) | normal objects \
         median / mean (deg) |\n|---|---|---|---|---:|---:|---:|---|---|\n",
    );
    for (c, t) in &trained {
        let (depth, normal) = t.geometry_errors.as_ref().map_or_else(
            || ("—".to_owned(), "—".to_owned()),
            |e| {
                (
                    format!(
                        "{:.1} / {:.1}",
                        e.depth_surface_m.median * 1e3,
                        e.depth_surface_m.mean * 1e3
                    ),
                    format!(
                        "{:.1} / {:.1}",
                        e.normal_object_deg.median, e.normal_object_deg.mean
                    ),
                )
            },
        );
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.3} | {:.2} | {depth} | {normal} |",
            c.scene,
            c.method,
            fit(&t.geometry),
            fit(&t.features),
            if t.feature_samples_seen == 0 {
                "—".to_owned()
            } else {
                t.feature_samples_seen.to_string()
            },
            t.final_distill_loss,
            t.geometry_psnr_db,
        );
    }
    let unconverged = r.unconverged_fields().len();
    if unconverged > 0 {
        let _ = writeln!(
            s,
            "\n{unconverged} training(s) stopped at their maximum without converging: their \
             numbers are budget-limited."
        );
    }
    s
}

/// The markdown of `tables.md`.
pub fn tables_markdown(config: &RunConfig, r: &RunResults) -> String {
    let mut s = format!(
        "# ggbench run: preset {}, seed {}\n\n{} scenes, config_hash {}, git {}\n\n",
        r.preset,
        r.seed,
        r.scenes.len(),
        r.config_hash,
        config.git_revision
    );
    for t in table_sections(config, r) {
        let _ = write!(s, "## {}\n\n{}\n\n", t.title, t.body.trim_end());
        if !t.note.is_empty() {
            let _ = write!(s, "{}\n\n", t.note);
        }
        for (id, what) in &t.rows {
            let _ = writeln!(s, "- `{id}`: {what}");
        }
        if !t.rows.is_empty() {
            s.push('\n');
        }
    }
    let _ = write!(
        s,
        "## Failures\n\n{}\n## Training\n\n{}\n## Simulated 2D models on the scan views\n\n{}",
        failures_markdown(r),
        training_markdown(r),
        perception_markdown(config, r)
    );
    s
}

/// Escapes text for HTML.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A markdown table (our own `|`-rows, second row the alignment) as an HTML table; other
/// text as paragraphs.
fn markdown_block_html(md: &str) -> String {
    let mut html = String::new();
    let mut rows = md.lines().filter(|l| l.starts_with('|')).peekable();
    if rows.peek().is_some() {
        html += "<table>\n";
        for (i, line) in rows.enumerate() {
            if i == 1 {
                continue;
            }
            let cells: Vec<&str> = line.trim().trim_matches('|').split('|').collect();
            let tag = if i == 0 { "th" } else { "td" };
            html += "<tr>";
            for c in cells {
                let _ = write!(html, "<{tag}>{}</{tag}>", escape(c.trim()));
            }
            html += "</tr>\n";
        }
        html += "</table>\n";
    }
    for line in md
        .lines()
        .filter(|l| !l.starts_with('|') && !l.trim().is_empty())
    {
        let _ = writeln!(html, "<p>{}</p>", escape(line));
    }
    html
}

fn plot_or_note(svg: Result<String, metrics::MetricsError>) -> String {
    match svg {
        // The SVG document, without its XML prolog if any, inline.
        Ok(s) => format!("<div class=\"plot\">{s}</div>\n"),
        Err(e) => format!("<p>No plot: {}</p>\n", escape(&e.to_string())),
    }
}

/// A Table I row's bar: its value, CI and the paper's value.
type BarOf = dyn Fn(&metrics::Table1Row) -> (f64, metrics::Interval, Option<f64>);

fn plots_html(r: &RunResults) -> String {
    let mut h = String::new();
    if !r.table1.is_empty() {
        let pct = |v: f64| 100.0 * v;
        let bars = |value: &BarOf| {
            r.table1
                .iter()
                .map(|row| {
                    let (v, ci, paper) = value(row);
                    Bar {
                        label: row.method.clone(),
                        value: pct(v),
                        ci: Some(metrics::Interval {
                            lo: pct(ci.lo),
                            hi: pct(ci.hi),
                        }),
                        paper,
                    }
                })
                .collect::<Vec<Bar>>()
        };
        let miou = bars(&|row| {
            (
                row.miou,
                row.miou_ci,
                metrics::paper::table1(&row.method).map(|p| p.miou_pct),
            )
        });
        let acc = bars(&|row| {
            (
                row.accuracy,
                row.accuracy_ci,
                metrics::paper::table1(&row.method).map(|p| p.accuracy_pct),
            )
        });
        h += &plot_or_note(bar_chart_svg(
            "Table I: mIoU (95% CI; red: the paper's)",
            "mIoU %",
            &miou,
            100.0,
        ));
        h += &plot_or_note(bar_chart_svg(
            "Table I: localisation accuracy (95% CI; red: the paper's)",
            "accuracy %",
            &acc,
            100.0,
        ));
    }
    if !r.table2.is_empty() {
        let bars: Vec<Bar> = r
            .table2
            .iter()
            .map(|row| Bar {
                label: metrics::records::row_label(&row.method, row.engine.as_deref()),
                value: 100.0 * row.success_rate,
                ci: Some(metrics::Interval {
                    lo: 100.0 * row.success_ci.lo,
                    hi: 100.0 * row.success_ci.hi,
                }),
                paper: metrics::paper::table2(&row.method),
            })
            .collect();
        h += &plot_or_note(bar_chart_svg(
            "Table II: grasp success (95% CI; red: the paper's)",
            "success %",
            &bars,
            100.0,
        ));
        let failures: Vec<(String, std::collections::BTreeMap<String, u32>)> = r
            .table2
            .iter()
            .map(|row| {
                (
                    metrics::records::row_label(&row.method, row.engine.as_deref()),
                    row.failures.clone(),
                )
            })
            .collect();
        h += &plot_or_note(stacked_failures_svg("Table II: failure reasons", &failures));
    }
    if h.is_empty() {
        h += "<p>No plots: no table was built in this run.</p>\n";
    }
    h
}

/// The definitions of every metric the report shows.
const METRICS_HTML: &str = "<dl>\
<dt>mIoU (Table I)</dt><dd>For each (query, eval view) record: the IoU of the pixels whose \
relevance reaches the threshold with the queried object's ground-truth mask; the mean over all \
records of a method. 95% CI: percentile cluster bootstrap over queries.</dd>\
<dt>Loc. acc. (localisation accuracy, Table I)</dt><dd>The share of records whose single most \
relevant pixel lies on the queried object. It asks only where the best pixel is, not how much \
of the object is found: a method can score 100% accuracy at 0 mIoU when its best pixel is right \
but no pixel reaches the threshold.</dd>\
<dt>Found (Table I)</dt><dd>The share of records where some pixel of the target reaches the \
relevance threshold.</dd>\
<dt>Success (Table II)</dt><dd>A trial succeeds when the target's centre of mass is lifted at \
least 10 cm and stays up for the whole 3 s hold, with the object between the pads; 95% CI: \
percentile bootstrap over trials, Wilson interval beside it.</dd>\
<dt>Moved-object IoU (Table III)</dt><dd>After the pick-and-place: the IoU of the field's mask \
of the moved object with its ground-truth mask on the new scene's eval views.</dd>\
<dt>PSNR, depth error (Table III, Training)</dt><dd>Rendered colour against the reference \
(ground truth or the full rebuild) in dB; depth error: mean absolute difference (m) over \
pixels with a surface. Training's depth and normal errors: median and mean over table and \
object pixels of the eval views.</dd>\
<dt>Converged (Training)</dt><dd>The training stopped because its window-mean loss improved \
by less than the rule's tolerance; NOT CONVERGED: it stopped at its maximum.</dd>\
<dt>Kappa (physics agreement)</dt><dd>Cohen's kappa of the two engines' success labels over \
the same trials; 1: full agreement beyond chance.</dd>\
</dl>\n";

/// The resolved configuration as a two-column table of dotted keys.
fn config_table_html(config: &RunConfig) -> String {
    fn walk(prefix: &str, v: &serde_json::Value, rows: &mut Vec<(String, String)>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&key, v, rows);
                }
            }
            other => rows.push((prefix.to_owned(), other.to_string())),
        }
    }
    let mut rows = Vec::new();
    match serde_json::to_value(&config.config) {
        Ok(v) => walk("", &v, &mut rows),
        Err(e) => {
            return format!(
                "<p>Configuration not shown: {}</p>\n",
                escape(&e.to_string())
            );
        }
    }
    let mut h = String::from("<table class=\"config\"><tr><th>key</th><th>value</th></tr>\n");
    for (k, v) in rows {
        let _ = writeln!(
            h,
            "<tr><td><code>{}</code></td><td>{}</td></tr>",
            escape(&k),
            escape(&v)
        );
    }
    h + "</table>\n"
}

/// An image source: the relative path, or the PNG itself as a data URI.
fn image_src(path: &str, out: &Path, images: ReportImages) -> Option<String> {
    let file = out.join(path);
    match images {
        ReportImages::Linked => file.exists().then(|| escape(path)),
        ReportImages::Embedded => {
            use base64::Engine as _;
            let bytes = std::fs::read(&file).ok()?;
            Some(format!(
                "data:image/png;base64,{}",
                base64::engine::general_purpose::STANDARD.encode(bytes)
            ))
        }
    }
}

/// The figures of one scene, by kind; a kind the scene lacks says why.
fn scene_figures_html(
    config: &RunConfig,
    r: &RunResults,
    scene: &str,
    out: &Path,
    images: ReportImages,
) -> String {
    let prefix = format!("figures/{scene}/");
    let mut h = String::new();
    for kind in FigureKind::ALL {
        let figs: Vec<_> = r
            .figures
            .iter()
            .filter(|f| f.kind == kind && f.path.starts_with(&prefix))
            .collect();
        let why = figure_missing_reason(config, r, scene, kind);
        if figs.is_empty() && why.is_none() {
            // A kind this run never draws (e.g. `Other`): no empty heading.
            continue;
        }
        let _ = writeln!(h, "<h4>{}</h4>", escape(kind.title()));
        if figs.is_empty() {
            let _ = writeln!(
                h,
                "<p class=\"missing-figure\">Not drawn: {}.</p>",
                escape(why.as_deref().unwrap_or("no reason was recorded"))
            );
            continue;
        }
        h += "<div class=\"gallery\">\n";
        for f in figs {
            let panels = if f.panels.is_empty() {
                String::new()
            } else {
                format!(" <em>Panels: {}.</em>", escape(&f.panels.join(" | ")))
            };
            match image_src(&f.path, out, images) {
                Some(src) => {
                    let img = format!(
                        "<img src=\"{src}\" loading=\"lazy\" alt=\"{}\">",
                        escape(&f.caption)
                    );
                    // Linked: the image opens full size; embedded: no file to open.
                    let img = match images {
                        ReportImages::Linked => {
                            format!("<a href=\"{}\">{img}</a>", escape(&f.path))
                        }
                        ReportImages::Embedded => img,
                    };
                    let _ = writeln!(
                        h,
                        "<figure>{img}<figcaption>{c}{panels}</figcaption></figure>",
                        c = escape(&f.caption)
                    );
                }
                None => {
                    let _ = writeln!(
                        h,
                        "<figure><figcaption class=\"missing\">{} (file missing: {})</figcaption></figure>",
                        escape(&f.caption),
                        escape(&f.path)
                    );
                }
            }
        }
        h += "</div>\n";
    }
    h
}

/// Why `scene` has no figure of `kind`, when it would have one in this run: a recorded note,
/// a failed drawing or stage, or a table that was not requested. `None`: the run never draws
/// this kind.
fn figure_missing_reason(
    config: &RunConfig,
    r: &RunResults,
    scene: &str,
    kind: FigureKind,
) -> Option<String> {
    let (table, label, stage) = match kind {
        FigureKind::RelevanceMap => (TableId::Table1, "Fig. 3", "table1"),
        FigureKind::DepthNormal => (TableId::Table1, "Fig. 4", "table1"),
        FigureKind::GraspProposals => (TableId::Table1, "Fig. 5", "table1"),
        FigureKind::UpdateBeforeAfter => (TableId::Table3, "", "table3"),
        FigureKind::GraspKeyframes => (TableId::Table2, "grasp keyframes", "table2"),
        FigureKind::Other => return None,
    };
    if !config.config.tables.contains(&table) {
        return Some(format!("Table {} was not requested", table.number()));
    }
    if let Some(n) = r
        .figure_notes
        .iter()
        .find(|n| n.scene == scene && n.kind == kind)
    {
        return Some(n.reason.clone());
    }
    let failed = |f: &metrics::SceneFailure| {
        f.scene == scene
            && ((f.stage == crate::figures::STAGE_NAME
                && !label.is_empty()
                && f.reason.starts_with(label))
                || (f.stage == stage && f.method.is_none()))
    };
    if let Some(f) = r.failures.iter().find(|f| failed(f)) {
        return Some(format!("stage {} failed: {}", f.stage, f.reason));
    }
    Some("the stage found nothing to draw".to_owned())
}

/// Mean of `x`, 0 for none.
fn mean(x: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = x.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// The records of `scene` (`scene_of` gives a record's scene).
fn of_scene<'a, T>(records: &'a [T], scene: &str, scene_of: impl Fn(&T) -> &String) -> Vec<&'a T> {
    records.iter().filter(|x| scene_of(x) == scene).collect()
}

/// One scene's collapsible section: its tables, trials, training curves, figures and
/// failures.
fn scene_section_html(
    config: &RunConfig,
    r: &RunResults,
    scene: &str,
    out: &Path,
    images: ReportImages,
) -> String {
    let queries = of_scene(&r.detail.query_records, scene, |q| &q.scene);
    let trials = of_scene(&r.detail.trial_records, scene, |t| &t.scene);
    let updates = of_scene(&r.detail.update_records, scene, |u| &u.scene);
    let costs = of_scene(&r.detail.method_costs, scene, |c| &c.scene);
    let failures = of_scene(&r.failures, scene, |f| &f.scene);
    let ours_miou = mean(queries.iter().filter(|q| q.method == "ours").map(|q| q.iou));
    let ours_trials: Vec<_> = trials.iter().filter(|t| t.method == "ours").collect();
    let mut h = format!(
        "<details class=\"scene\" id=\"scene-{id}\"{open}><summary><b>{name}</b>: ours mIoU {miou:.1}%, \
         ours grasps {ok}/{n}, {nf} failure{s}</summary>\n",
        id = escape(scene),
        // A one-scene run shows its scene open.
        open = if r.scenes.len() == 1 { " open" } else { "" },
        name = escape(scene),
        miou = 100.0 * ours_miou,
        ok = ours_trials.iter().filter(|t| t.success).count(),
        n = ours_trials.len(),
        nf = failures.len(),
        s = if failures.len() == 1 { "" } else { "s" },
    );
    // Table I on this scene.
    let mut methods: Vec<&str> = Vec::new();
    for q in &queries {
        if !methods.contains(&q.method.as_str()) {
            methods.push(&q.method);
        }
    }
    if !methods.is_empty() {
        h += "<h4>Table I on this scene</h4>\n<table><tr><th>method</th><th>records</th>\
              <th>mIoU %</th><th>loc. acc. %</th><th>found %</th></tr>\n";
        for m in &methods {
            let rs: Vec<_> = queries.iter().filter(|q| q.method == *m).collect();
            let share = |f: &dyn Fn(&metrics::QueryRecord) -> bool| {
                100.0 * rs.iter().filter(|q| f(q)).count() as f64 / rs.len().max(1) as f64
            };
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td></tr>",
                escape(m),
                rs.len(),
                100.0 * mean(rs.iter().map(|q| q.iou)),
                share(&|q| q.hit),
                share(&|q| q.found),
            );
        }
        h += "</table>\n<details><summary>Every query record</summary><table><tr><th>method</th>\
              <th>query</th><th>view</th><th>IoU</th><th>best pixel on target</th></tr>\n";
        for q in &queries {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{}</td></tr>",
                escape(&q.method),
                escape(&q.query),
                q.view,
                q.iou,
                if q.hit { "yes" } else { "no" }
            );
        }
        h += "</table></details>\n";
    }
    if !trials.is_empty() {
        h += "<h4>Table II trials on this scene</h4>\n<table><tr><th>method</th><th>object</th>\
              <th>trial</th><th>outcome</th><th>lift (cm)</th></tr>\n";
        for t in &trials {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{} ({})</td><td>{}</td><td class=\"{}\">{}</td><td>{:.1}</td></tr>",
                escape(&t.row_label()),
                escape(&t.target_type),
                t.target_instance,
                t.trial,
                if t.success { "improved" } else { "regressed" },
                if t.success {
                    "success".to_owned()
                } else {
                    escape(&t.reason)
                },
                100.0 * t.lift_m,
            );
        }
        h += "</table>\n";
    }
    if !updates.is_empty() {
        h += "<h4>Table III on this scene</h4>\n<table><tr><th>method</th><th>views</th>\
              <th>time (s)</th><th>moved-object IoU %</th><th>second grasp</th><th>PSNR (dB)</th></tr>\n";
        for u in &updates {
            let opt =
                |v: Option<f64>, k: f64| v.map_or("—".to_owned(), |v| format!("{:.1}", k * v));
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                escape(&u.method),
                u.viewpoints,
                u.time_s,
                opt(u.moved_object_iou, 100.0),
                u.second_grasp_success
                    .map_or("—", |s| if s { "success" } else { "failed" }),
                opt(u.psnr_db, 1.0),
            );
        }
        h += "</table>\n";
    }
    h += &training_curves_html(&costs);
    h += &scene_figures_html(config, r, scene, out, images);
    if !failures.is_empty() {
        h += "<h4>Failures on this scene</h4>\n<ul>\n";
        for f in &failures {
            let _ = writeln!(
                h,
                "<li>{}{}: {}</li>",
                escape(&f.stage),
                f.method
                    .as_deref()
                    .map(|m| format!(" / {}", escape(m)))
                    .unwrap_or_default(),
                escape(&f.reason)
            );
        }
        h += "</ul>\n";
    }
    h + "</details>\n"
}

/// The loss curves of one scene's trainings: the geometry (shared by the field methods: drawn
/// once) and each method's features, against iteration (log scale: the losses differ by
/// orders of magnitude).
fn training_curves_html(costs: &[&metrics::MethodCost]) -> String {
    let curve = |f: &metrics::Fit| -> Vec<(f64, f64)> {
        f.loss_curve
            .iter()
            .enumerate()
            .map(|(k, l)| (((k + 1) as f64) * f.window as f64, *l))
            .collect()
    };
    let mut geometry: Vec<Series> = Vec::new();
    let mut features: Vec<Series> = Vec::new();
    let mut rows = String::new();
    for c in costs {
        let Some(t) = &c.training else { continue };
        if let Some(g) = &t.geometry {
            let points = curve(g);
            if !geometry.iter().any(|s| s.points == points) {
                geometry.push(Series {
                    label: format!("geometry ({})", c.method),
                    points,
                });
            }
        }
        if let Some(f) = &t.features {
            features.push(Series {
                label: c.method.clone(),
                points: curve(f),
            });
        }
        let fit = |f: &Option<metrics::Fit>| fit_cell(f, "<b>NOT CONVERGED</b>");
        let _ = writeln!(
            rows,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td></tr>",
            escape(&c.method),
            fit(&t.geometry),
            fit(&t.features),
            c.train_seconds,
            c.gaussians
        );
    }
    if rows.is_empty() {
        return String::new();
    }
    let mut h = format!(
        "<h4>Training on this scene</h4>\n<table><tr><th>method</th><th>geometry iterations</th>\
         <th>feature iterations</th><th>train (s)</th><th>Gaussians</th></tr>\n{rows}</table>\n"
    );
    let positive = |s: &[Series]| s.iter().all(|s| s.points.iter().all(|p| p.1 > 0.0));
    if !geometry.is_empty() {
        h += &plot_or_note(line_chart_svg(
            "Geometry loss per window",
            "iteration",
            "window-mean loss",
            &geometry,
            positive(&geometry),
        ));
    }
    if !features.is_empty() {
        h += &plot_or_note(line_chart_svg(
            "Feature loss per window, by method",
            "iteration",
            "window-mean loss",
            &features,
            positive(&features),
        ));
    }
    h
}

/// The `report.html` of a run (inline CSS and SVG plots; the PNG figures linked or, with
/// [`ReportImages::Embedded`] in the run's configuration, embedded).
pub fn report_html(config: &RunConfig, r: &RunResults, out: &Path) -> String {
    report_html_with(config, r, out, None)
}

/// [`report_html`] with a section comparing the run with a baseline (`bench run --baseline`):
/// `(baseline path, the comparison's HTML section)`, placed after the tables.
pub fn report_html_with(
    config: &RunConfig,
    r: &RunResults,
    out: &Path,
    comparison: Option<(&str, &str)>,
) -> String {
    let images = config.report_images;
    let m = &config.machine;
    let mut h = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>ggbench: preset {p}, seed {s}</title>\n<style>\
         body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0;font-size:0.9em}}\
         td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         td:first-child,th:first-child{{text-align:left}}th{{background:#eee}}\
         table.config td{{text-align:left}}\
         .plot{{display:inline-block;margin:0.5em}}\
         .gallery{{display:flex;flex-wrap:wrap;gap:1em}}\
         figure{{margin:0;max-width:100%}}figure img{{max-width:100%;border:1px solid #ccc}}\
         figcaption{{font-size:0.85em}}.regressed,.missing{{background:#fdd}}\
         .improved{{background:#dfd}}details.scene{{border:1px solid #ccc;padding:0.3em 0.8em;\
         margin:0.6em 0}}details.scene>summary{{cursor:pointer;font-size:1.1em}}\
         .missing-figure{{color:#555;font-style:italic}}nav a{{margin-right:0.8em}}\
         </style></head><body>\n\
         <h1>ggbench: preset {p}, seed {s}</h1>\n\
         <p>{n} scene{plural}; {secs:.1} s of scene work. {files}</p>\n\
         <nav><a href=\"#summary\">Summary</a><a href=\"#scenes\">Scenes</a>{scene_links}</nav>\n",
        p = escape(&r.preset),
        s = r.seed,
        n = r.scenes.len(),
        plural = if r.scenes.len() == 1 { "" } else { "s" },
        secs = r.timings.total_seconds,
        files = match images {
            ReportImages::Linked =>
                "Files: <a href=\"results.json\">results.json</a>, \
                <a href=\"tables.md\">tables.md</a>, <a href=\"config.json\">config.json</a>.",
            ReportImages::Embedded =>
                "This page embeds its images (<code>--self-contained</code>); \
                the run folder beside it has results.json, tables.md and config.json.",
        },
        scene_links = r
            .scenes
            .iter()
            .map(|s| format!("<a href=\"#scene-{0}\">{0}</a>", escape(s)))
            .collect::<String>(),
    );
    h += "<h2 id=\"summary\">Summary</h2>\n";
    let _ = writeln!(
        h,
        "<table class=\"config\"><tr><th colspan=\"2\">Provenance</th></tr>\
         <tr><td>revision (at build time)</td><td><code>{git}</code></td></tr>\
         <tr><td>config_hash</td><td><code>{hash}</code></td></tr>\
         <tr><td>machine</td><td>{cpu}; {cpus} logical CPUs; {mem:.1} GiB; {os}/{arch}</td></tr>\
         <tr><td>rasterizer backend</td><td>{backend} ({device})</td></tr>\
         <tr><td>threads</td><td>{threads}</td></tr></table>",
        git = escape(&config.git_revision),
        hash = escape(&r.config_hash),
        cpu = escape(if m.cpu_model.is_empty() {
            "unknown CPU"
        } else {
            &m.cpu_model
        }),
        cpus = m.cpus,
        mem = m.memory_bytes as f64 / f64::from(1u32 << 30),
        os = escape(&m.os),
        arch = escape(&m.arch),
        backend = escape(&config.backend),
        device = escape(if config.backend_device.is_empty() {
            "device not recorded"
        } else {
            &config.backend_device
        }),
        threads = config.threads,
    );
    for t in table_sections(config, r) {
        let _ = writeln!(h, "<h3>{}</h3>", escape(&t.title));
        h += &markdown_block_html(&t.body);
        if !t.note.is_empty() {
            let _ = writeln!(h, "<p><small>{}</small></p>", escape(t.note));
        }
        if !t.rows.is_empty() {
            h += "<ul class=\"rows\">\n";
            for (id, what) in &t.rows {
                let _ = writeln!(
                    h,
                    "<li><small><code>{}</code>: {}</small></li>",
                    escape(id),
                    escape(what)
                );
            }
            h += "</ul>\n";
        }
    }
    if let Some((baseline, section)) = comparison {
        let _ = writeln!(
            h,
            "<h2>Against baseline {}</h2>\n<p><small>Paired record by record (as <code>bench \
             compare</code>): differences with their 95% CIs; rows marked regressed or missing \
             fail the gate.</small></p>",
            escape(baseline)
        );
        h += section;
    }
    h += "<h3>Plots</h3>\n";
    h += &plots_html(r);
    h += "<h3>Failures</h3>\n";
    h += &markdown_block_html(&failures_markdown(r));
    h += "<h3>Training</h3>\n";
    h += &markdown_block_html(&training_markdown(r));
    h += "<details><summary><b>Metric definitions</b></summary>\n";
    h += METRICS_HTML;
    h += "</details>\n<details><summary><b>Configuration</b> (resolved, as hashed)</summary>\n";
    h += &config_table_html(config);
    h += "</details>\n<details><summary><b>Simulated 2D models on the scan views</b></summary>\n";
    h += &markdown_block_html(&perception_markdown(config, r));
    h += "</details>\n<h2 id=\"scenes\">Scenes</h2>\n<p><small>One section per scene (click to \
          open): its tables, trials, training curves, figures and failures.</small></p>\n";
    for scene in &r.scenes {
        h += &scene_section_html(config, r, scene, out, images);
    }
    h += "</body></html>\n";
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_tables_become_html_tables() {
        let h = markdown_block_html("| a | b |\n|---|---:|\n| x<y | 2 |\nnote & more\n");
        assert!(h.contains("<tr><th>a</th><th>b</th></tr>"), "{h}");
        assert!(h.contains("<td>x&lt;y</td><td>2</td>"), "{h}");
        assert!(h.contains("<p>note &amp; more</p>"), "{h}");
        assert!(!h.contains("---"), "{h}");
    }
}
