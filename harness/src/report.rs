//! `tables.md` and `report.html` of a run, from its aggregated results.

use std::fmt::Write as _;
use std::path::Path;

use metrics::plots::{Bar, bar_chart_svg, stacked_failures_svg};
use metrics::render::{table1_markdown, table2_markdown, table3_markdown};

use crate::registry::TableId;
use crate::results::FigureKind;
use crate::results::{RunConfig, RunResults};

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
    if r.failures.is_empty() {
        return "No stage failed.\n".into();
    }
    let mut s = String::from("| scene | stage | method | reason |\n|---|---|---|---|\n");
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
    let fit = |f: &Option<metrics::Fit>| match f {
        Some(f) if f.converged => format!("{} (converged)", f.iterations),
        Some(f) => format!("{} **NOT CONVERGED**", f.iterations),
        None => "—".into(),
    };
    let mut s = String::from(
        "| scene | method | geometry iterations | feature iterations | feature samples | \
         distill loss | PSNR (dB) | depth table+objects median / mean (mm) | normal objects \
         median / mean (deg) |\n|---|---|---|---|---:|---:|---:|---|---|\n",
    );
    let mut unconverged = 0;
    for (c, t) in &trained {
        for f in [&t.geometry, &t.features].into_iter().flatten() {
            if !f.converged {
                unconverged += 1;
            }
        }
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

fn plots_html(r: &RunResults) -> String {
    let mut h = String::new();
    if !r.table1.is_empty() {
        let pct = |v: f64| 100.0 * v;
        let miou: Vec<Bar> = r
            .table1
            .iter()
            .map(|row| Bar {
                label: row.method.clone(),
                value: pct(row.miou),
                ci: Some(metrics::Interval {
                    lo: pct(row.miou_ci.lo),
                    hi: pct(row.miou_ci.hi),
                }),
            })
            .collect();
        let acc: Vec<Bar> = r
            .table1
            .iter()
            .map(|row| Bar {
                label: row.method.clone(),
                value: pct(row.accuracy),
                ci: Some(metrics::Interval {
                    lo: pct(row.accuracy_ci.lo),
                    hi: pct(row.accuracy_ci.hi),
                }),
            })
            .collect();
        h += &plot_or_note(bar_chart_svg(
            "Table I: mIoU (95% CI)",
            "mIoU %",
            &miou,
            100.0,
        ));
        h += &plot_or_note(bar_chart_svg(
            "Table I: localisation accuracy (95% CI)",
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
            })
            .collect();
        h += &plot_or_note(bar_chart_svg(
            "Table II: grasp success (95% CI)",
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

fn gallery_html(r: &RunResults, out: &Path) -> String {
    let mut h = String::new();
    for kind in FigureKind::ALL {
        let figs: Vec<_> = r.figures.iter().filter(|f| f.kind == kind).collect();
        let _ = writeln!(h, "<h3>{}</h3>", escape(kind.title()));
        if figs.is_empty() {
            h += "<p>No figures of this kind in this run (the stage that draws them is not built or did not run).</p>\n";
            continue;
        }
        h += "<div class=\"gallery\">\n";
        for f in figs {
            let missing = if out.join(&f.path).exists() {
                ""
            } else {
                " (file missing)"
            };
            let _ = writeln!(
                h,
                "<figure><a href=\"{p}\"><img src=\"{p}\" loading=\"lazy\" alt=\"{c}\"></a><figcaption>{c}{missing}</figcaption></figure>",
                p = escape(&f.path),
                c = escape(&f.caption)
            );
        }
        h += "</div>\n";
    }
    h
}

/// The self-contained `report.html` (inline CSS and SVG plots; `<img>` links to the PNG
/// figures under `figures/`).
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
    let mut h = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>ggbench: preset {p}, seed {s}</title>\n<style>\
         body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0;font-size:0.9em}}\
         td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         td:first-child,th:first-child{{text-align:left}}th{{background:#eee}}\
         .plot{{display:inline-block;margin:0.5em}}\
         .gallery{{display:flex;flex-wrap:wrap;gap:1em}}\
         figure{{margin:0;max-width:100%}}figure img{{max-width:100%;border:1px solid #ccc}}\
         figcaption{{font-size:0.85em}}.regressed,.missing{{background:#fdd}}\
         .improved{{background:#dfd}}</style></head><body>\n\
         <h1>ggbench: preset {p}, seed {s}</h1>\n\
         <p>{n} scenes; config_hash {hash}; git {git}; {threads} threads on {os}/{arch}; \
         {secs:.1} s of scene work. Files: <a href=\"results.json\">results.json</a>, \
         <a href=\"tables.md\">tables.md</a>, <a href=\"config.json\">config.json</a>.</p>\n",
        p = escape(&r.preset),
        s = r.seed,
        n = r.scenes.len(),
        hash = escape(&r.config_hash),
        git = escape(&config.git_revision),
        threads = config.threads,
        os = escape(&config.machine.os),
        arch = escape(&config.machine.arch),
        secs = r.timings.total_seconds,
    );
    h += "<h2>Tables</h2>\n";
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
    h += "<h2>Plots</h2>\n";
    h += &plots_html(r);
    h += "<h2>Failures</h2>\n";
    h += &markdown_block_html(&failures_markdown(r));
    h += "<h2>Figures</h2>\n";
    h += &gallery_html(r, out);
    h += "<h2>Simulated 2D models on the scan views</h2>\n";
    h += &markdown_block_html(&perception_markdown(config, r));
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
