//! `report.html`: one self-contained page per run and per sweep that opens from disk with no
//! server. It holds the success curves with their Wilson 95 % intervals (inline SVG), the
//! report's tables, a few admitted and rejected rollouts of every iteration as videos (H.264,
//! embedded as data URLs) with their verdicts, and the settings.
//!
//! The page checks itself when it loads: a script records every error (`window.onerror`,
//! `console.error`, a video that fails to load) and writes what it found into the
//! `#self-check` element, so a headless browser can read the result from the DOM.

use std::fmt::Write as _;
use std::path::Path;

use base64::Engine as _;
use s2s_data::lerobot::write_atomic;
use s2s_data::video::VideoEncoder;
use s2s_data::{Image, LeRobotDataset};

use crate::EngineError;
use crate::evaluation::wilson_95;
use crate::report::{GridSize, Report};
use crate::sweep::SweepReport;

/// Rollouts shown per iteration and task, of each kind (admitted, rejected).
const CLIPS_PER_KIND: usize = 2;

/// Escapes text for HTML element content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Inline markup of one line of the report's markdown: `code` spans; everything escaped.
fn inline(text: &str) -> String {
    let mut out = String::new();
    for (k, part) in text.split('`').enumerate() {
        if k % 2 == 1 {
            let _ = write!(out, "<code>{}</code>", escape(part));
        } else {
            out.push_str(&escape(part));
        }
    }
    out
}

/// The subset of markdown the reports write (headings, pipe tables, paragraphs) as HTML. An
/// image line is replaced by `figure`.
fn markdown_to_html(markdown: &str, figure: &str) -> String {
    let mut out = String::new();
    let mut table: Vec<Vec<String>> = Vec::new();
    let flush = |table: &mut Vec<Vec<String>>, out: &mut String| {
        if table.is_empty() {
            return;
        }
        out.push_str("<table>\n");
        for (k, row) in table.iter().enumerate() {
            // The second row of a pipe table is its alignment line.
            if k == 1 && row.iter().all(|cell| !cell.is_empty() && cell.chars().all(|c| c == '-' || c == ':')) {
                continue;
            }
            let tag = if k == 0 { "th" } else { "td" };
            out.push_str("<tr>");
            for cell in row {
                let _ = write!(out, "<{tag}>{}</{tag}>", inline(cell));
            }
            out.push_str("</tr>\n");
        }
        out.push_str("</table>\n");
        table.clear();
    };
    for line in markdown.lines() {
        let line = line.trim_end();
        if let Some(cells) = line.strip_prefix('|') {
            table.push(cells.trim_end_matches('|').split('|').map(|c| c.trim().to_string()).collect());
            continue;
        }
        flush(&mut table, &mut out);
        if let Some(title) = line.strip_prefix("# ") {
            let _ = writeln!(out, "<h1>{}</h1>", inline(title));
        } else if let Some(title) = line.strip_prefix("## ") {
            let _ = writeln!(out, "<h2>{}</h2>", inline(title));
        } else if line.starts_with("![") {
            out.push_str(figure);
        } else if !line.is_empty() {
            let _ = writeln!(out, "<p>{}</p>", inline(line));
        }
    }
    flush(&mut table, &mut out);
    out
}

/// One curve of the success plot: a rate per iteration, each with its interval.
struct Curve {
    label: String,
    /// (iteration, rate, low, high).
    points: Vec<(f64, f64, f64, f64)>,
    dashed: bool,
}

/// Rates (0-1) per iteration with their intervals, as an SVG line plot with shaded bands.
/// `markers`: single points with intervals drawn at an iteration (held-out figures).
fn success_plot(title: &str, curves: &[Curve], markers: &[Curve], iterations: u32) -> String {
    let (width, height, margin) = (720.0, 380.0, 56.0);
    let plot_w = width - 2.0 * margin - 150.0;
    let plot_h = height - 2.0 * margin;
    // Half an iteration of room on the right for the held-out markers.
    let span = f64::from(iterations.max(2) - 1) + if markers.is_empty() { 0.0 } else { 0.5 };
    let x = |i: f64| margin + plot_w * i / span;
    let y = |r: f64| margin + plot_h * (1.0 - r.clamp(0.0, 1.0));
    let mut svg = format!(
        "<svg class=\"plot\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {width} {height}\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    let _ = writeln!(svg, "<text x=\"{margin}\" y=\"{}\">{}</text>", margin - 18.0, escape(title));
    let _ = writeln!(svg, "<rect x=\"{margin}\" y=\"{margin}\" width=\"{plot_w}\" height=\"{plot_h}\" fill=\"none\" stroke=\"#888\"/>");
    for tick in 0..=4 {
        let r = f64::from(tick) / 4.0;
        let _ = writeln!(svg, "<line x1=\"{margin}\" x2=\"{}\" y1=\"{y0}\" y2=\"{y0}\" stroke=\"#eee\"/>", margin + plot_w, y0 = y(r));
        let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.0}%</text>", margin - 6.0, y(r) + 4.0, r * 100.0);
    }
    for i in 0..iterations.max(1) {
        let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{i}</text>", x(f64::from(i)), height - margin + 18.0);
    }
    let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">iteration</text>", margin + plot_w / 2.0, height - 14.0);
    let colours = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"];
    // Legend entries, one under another right of the plot.
    let mut legend = 0.0;
    let mut legend_entry = |svg: &mut String, colour: &str, symbol: &str, label: &str| {
        let _ = writeln!(
            svg,
            "<text x=\"{}\" y=\"{}\" fill=\"{colour}\">{symbol}{}</text>",
            margin + plot_w + 12.0,
            margin + 12.0 + 16.0 * legend,
            escape(label)
        );
        legend += 1.0;
    };
    for (k, curve) in curves.iter().enumerate() {
        let colour = colours[k % colours.len()];
        if curve.points.is_empty() {
            continue;
        }
        let upper: Vec<String> = curve.points.iter().map(|p| format!("{:.1},{:.1}", x(p.0), y(p.3))).collect();
        let lower: Vec<String> = curve.points.iter().rev().map(|p| format!("{:.1},{:.1}", x(p.0), y(p.2))).collect();
        let _ =
            writeln!(svg, "<polygon points=\"{} {}\" fill=\"{colour}\" fill-opacity=\"0.15\" stroke=\"none\"/>", upper.join(" "), lower.join(" "));
        let line: Vec<String> = curve.points.iter().map(|p| format!("{:.1},{:.1}", x(p.0), y(p.1))).collect();
        let dash = if curve.dashed { " stroke-dasharray=\"6 4\"" } else { "" };
        let _ = writeln!(svg, "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\"{dash}/>", line.join(" "));
        for p in &curve.points {
            let _ = writeln!(svg, "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3.5\" fill=\"{colour}\"/>", x(p.0), y(p.1));
        }
        legend_entry(&mut svg, colour, "", &curve.label);
    }
    for (k, marker) in markers.iter().enumerate() {
        let colour = colours[(curves.len() + k) % colours.len()];
        for p in &marker.points {
            // Side by side, so that markers at the same iteration do not hide each other.
            let px = x(p.0) + 8.0 * (k as f64 + 1.0);
            let _ = writeln!(
                svg,
                "<line x1=\"{px:.1}\" x2=\"{px:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-width=\"2\"/>",
                y(p.2),
                y(p.3)
            );
            let _ = writeln!(svg, "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"7\" height=\"7\" fill=\"{colour}\"/>", px - 3.5, y(p.1) - 3.5);
        }
        legend_entry(&mut svg, colour, "&#9632; ", &marker.label);
    }
    svg.push_str("</svg>\n");
    svg
}

fn run_plot(report: &Report) -> String {
    let mut tasks: Vec<String> = report.iterations.iter().flat_map(|i| i.tasks.iter().map(|t| t.task.clone())).collect();
    tasks.sort();
    tasks.dedup();
    let last = report.config.iterations.saturating_sub(1);
    let mut curves = Vec::new();
    let mut markers = Vec::new();
    for task in &tasks {
        let grid = GridSize::of(&report.config, task);
        let points = report
            .iterations
            .iter()
            .filter_map(|it| it.tasks.iter().find(|t| &t.task == task).map(|t| (it.iteration, t.success_rate)))
            .map(|(i, rate)| {
                let (low, high) = grid.interval(rate);
                (f64::from(i), rate, low, high)
            })
            .collect();
        let label = if tasks.len() > 1 { format!("collector, grid: {task}") } else { "collector, grid".to_string() };
        curves.push(Curve { label, points, dashed: false });
        let suffix = if tasks.len() > 1 { format!(", held-out: {task}") } else { ", held-out".to_string() };
        // The collectors' held-out figures as a dashed curve, the other models as markers.
        let mut collectors = Curve { label: format!("collector{suffix}"), points: Vec::new(), dashed: true };
        for row in report.held_out.iter().filter(|r| &r.task == task) {
            let rate = row.successes as f64 / row.episodes.max(1) as f64;
            let (low, high) = wilson_95(row.successes as usize, row.episodes as usize);
            match crate::run::collector_iteration(&row.model, last) {
                Some(i) => collectors.points.push((f64::from(i), rate, low, high)),
                None => {
                    markers.push(Curve { label: format!("{}{suffix}", row.model), points: vec![(f64::from(last), rate, low, high)], dashed: false })
                }
            }
        }
        collectors.points.sort_by(|a, b| a.0.total_cmp(&b.0));
        if !collectors.points.is_empty() {
            curves.push(collectors);
        }
    }
    success_plot("success with Wilson 95 % intervals", &curves, &markers, report.iterations.len() as u32)
}

/// A few admitted and rejected rollouts of one iteration, with their verdicts.
struct Clip {
    task: String,
    rollout: u64,
    admitted: bool,
    score: Option<f32>,
    success: Option<bool>,
    rationale: String,
    mp4: Vec<u8>,
}

/// Rationales from an iteration's verdicts.jsonl, by (instruction, rollout index).
fn rationales(path: &Path) -> std::collections::HashMap<(String, u64), String> {
    let mut out = std::collections::HashMap::new();
    let Ok(text) = std::fs::read_to_string(path) else { return out };
    for line in text.lines() {
        let Ok(value) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        let (Some(instruction), Some(rollout)) = (value["instruction"].as_str(), value["rollout"].as_u64()) else { continue };
        let rationale = value["judgement"]["rationale"].as_str().or(value["judgement"]["reason"].as_str()).unwrap_or("").to_string();
        out.insert((instruction.to_string(), rollout), rationale);
    }
    out
}

/// The cameras of each frame side by side, as one image (`None` if their heights differ).
fn side_by_side(images: &[Image]) -> Option<Image> {
    let height = images.first()?.height;
    images.iter().all(|i| i.height == height).then(|| Image::side_by_side(&images.iter().collect::<Vec<_>>()))
}

/// The clips of the rollouts dataset at `rollouts`: per task, the first admitted and rejected
/// ones by rollout index. A dataset that cannot be read gives no clips and a reason.
fn iteration_clips(rollouts: &Path, verdicts: &Path, scratch: &Path) -> Result<Vec<Clip>, String> {
    let dataset = LeRobotDataset::open(rollouts).map_err(|e| e.to_string())?;
    let rationales = rationales(verdicts);
    let mut picked: Vec<&s2s_data::EpisodeMeta> = Vec::new();
    let mut metas: Vec<&s2s_data::EpisodeMeta> = dataset.episodes().iter().filter(|m| m.provenance.is_some()).collect();
    metas.sort_by_key(|m| (m.tasks.first().cloned(), m.provenance.as_ref().map(|p| p.rollout_index)));
    for meta in metas {
        let admitted = meta.provenance.as_ref().and_then(|p| p.verdict_admitted).unwrap_or(false);
        let same = picked
            .iter()
            .filter(|m| m.tasks.first() == meta.tasks.first() && m.provenance.as_ref().and_then(|p| p.verdict_admitted).unwrap_or(false) == admitted)
            .count();
        if same < CLIPS_PER_KIND {
            picked.push(meta);
        }
    }
    let mut clips = Vec::new();
    for meta in picked {
        let episode = dataset.read_episode(meta.episode_index, true).map_err(|e| e.to_string())?;
        let provenance = &episode.provenance;
        let path = scratch.join(format!("clip-{}.mp4", meta.episode_index));
        let frames: Vec<Image> = episode.frames.iter().filter_map(|f| side_by_side(&f.images)).collect();
        let Some(first) = frames.first() else { continue };
        let mut encoder = VideoEncoder::create_preview(&path, first.width, first.height, episode.fps).map_err(|e| e.to_string())?;
        for frame in &frames {
            encoder.push(frame).map_err(|e| e.to_string())?;
        }
        encoder.finish().map_err(|e| e.to_string())?;
        let mp4 = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let _ = std::fs::remove_file(&path);
        clips.push(Clip {
            task: episode.task.clone(),
            rollout: provenance.rollout_index,
            admitted: provenance.verdict_admitted.unwrap_or(false),
            score: provenance.verdict_score,
            success: episode.success(),
            rationale: rationales.get(&(episode.instruction.clone(), provenance.rollout_index)).cloned().unwrap_or_default(),
            mp4,
        });
    }
    Ok(clips)
}

fn clips_html(clips: &[Clip]) -> String {
    let mut out = String::from("<div class=\"clips\">\n");
    for clip in clips {
        let verdict = if clip.admitted { "admitted" } else { "rejected" };
        let score = clip.score.map_or("no score".to_string(), |s| format!("score {s:.1}/10"));
        let truth = match clip.success {
            Some(true) => "succeeded (simulator)",
            Some(false) => "failed (simulator)",
            None => "outcome not recorded",
        };
        let _ = writeln!(
            out,
            "<figure class=\"clip {verdict}\"><video controls muted loop playsinline preload=\"auto\" src=\"data:video/mp4;base64,{}\"></video><figcaption><b>{verdict}</b>, {score}: {} rollout {}, {truth}<br><small>{}</small></figcaption></figure>",
            base64::engine::general_purpose::STANDARD.encode(&clip.mp4),
            escape(&clip.task),
            clip.rollout,
            escape(&clip.rationale)
        );
    }
    out.push_str("</div>\n");
    out
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}\
th{background:#f3f3f3}.clips{display:flex;flex-wrap:wrap;gap:12px}.clip{margin:0;width:260px}\
.clip video{width:256px;image-rendering:pixelated;border:3px solid #ccc}.admitted video{border-color:#2ca02c}\
.rejected video{border-color:#d62728}figcaption{font-size:12px}pre{background:#f6f6f6;padding:1em;overflow:auto}\
#self-check{color:#888;font-size:11px}";

/// Records errors from the first moment, then reports what loaded into `#self-check`.
const SELF_CHECK: &str = "<script>\n\
window.__errors=[];\n\
window.addEventListener('error',function(e){window.__errors.push(String(e.message||(e.target&&e.target.tagName)||'error'))},true);\n\
(function(){var original=console.error;console.error=function(){window.__errors.push(Array.prototype.join.call(arguments,' '));original.apply(console,arguments)}})();\n\
</script>\n";

const SELF_CHECK_END: &str = "<script>\n\
window.addEventListener('load',function(){\n\
var videos=Array.prototype.slice.call(document.querySelectorAll('video'));\n\
function report(){var loaded=videos.filter(function(v){return v.readyState>=2&&v.videoWidth>0}).length;\n\
var failed=videos.filter(function(v){return v.error}).length;\n\
var box=document.getElementById('self-check');\n\
box.setAttribute('data-errors',String(window.__errors.length+failed));\n\
box.setAttribute('data-videos',String(videos.length));box.setAttribute('data-videos-loaded',String(loaded));\n\
box.setAttribute('data-plots',String(document.querySelectorAll('svg.plot').length));\n\
box.textContent='self-check: '+document.querySelectorAll('svg.plot').length+' plot(s), '+loaded+' of '+videos.length+' videos loaded, '+(window.__errors.length+failed)+' error(s)'+(window.__errors.length?': '+window.__errors.join('; '):'');\n\
if(loaded+failed<videos.length){setTimeout(report,100)}}\n\
report()});\n\
</script>\n";

fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n{SELF_CHECK}</head>\n<body>\n{body}<p id=\"self-check\">self-check: not run</p>\n{SELF_CHECK_END}</body>\n</html>\n",
        escape(title)
    )
}

/// The run's report.html, from its report and the rollouts stored in `root`.
pub fn run_html(report: &Report, root: &Path) -> Result<String, EngineError> {
    let mut body = markdown_to_html(&report.markdown(), &run_plot(report));
    // A fresh directory of a random name (removed on drop): a name planted in the run
    // directory as a link is never written through.
    let scratch_dir = tempfile::Builder::new().prefix(".report-html-").tempdir_in(root).map_err(|e| EngineError::io(root, e))?;
    let scratch = scratch_dir.path().to_path_buf();
    body.push_str("<h2>Rollouts: a few admitted and rejected per iteration</h2>\n<p>Front and wrist cameras side by side. The verdict and score are the verifier's; \"succeeded/failed\" is the simulator's own outcome, which a VLM verifier does not see.</p>\n");
    let mut any = false;
    for it in &report.iterations {
        let dir = root.join("iterations").join(format!("iter-{:03}", it.iteration));
        let rollouts = dir.join("rollouts");
        if !rollouts.join("meta/info.json").is_file() {
            continue;
        }
        any = true;
        let _ = writeln!(body, "<h3>Iteration {}</h3>", it.iteration);
        match iteration_clips(&rollouts, &dir.join("verdicts.jsonl"), &scratch) {
            Ok(clips) if clips.is_empty() => body.push_str("<p>No rollouts stored.</p>\n"),
            Ok(clips) => body.push_str(&clips_html(&clips)),
            Err(reason) => {
                let _ = writeln!(body, "<p>The rollouts cannot be shown: {}</p>", escape(&reason));
            }
        }
    }
    drop(scratch_dir);
    if !any {
        body.push_str("<p>This run has no rollouts yet.</p>\n");
    }
    let _ = writeln!(body, "<h2>Settings</h2>\n<pre>{}</pre>", escape(&report.config.to_toml()));
    Ok(page("seed2scale run", &body))
}

/// Writes RUN_DIR/report.html.
pub fn write_run_html(report: &Report, root: &Path) -> Result<(), EngineError> {
    let html = run_html(report, root)?;
    write_atomic(&root.join("report.html"), html.as_bytes())?;
    Ok(())
}

/// The sweep's report.html: the mean and spread per iteration, the tables, links to each run's
/// own report.html.
pub fn sweep_html(sweep: &SweepReport, root: &Path) -> String {
    let mut tasks: Vec<String> = sweep.iterations.iter().map(|r| r.task.clone()).collect();
    tasks.sort();
    tasks.dedup();
    let iterations = sweep.iterations.iter().map(|r| r.iteration + 1).max().unwrap_or(1);
    let curves: Vec<Curve> = tasks
        .iter()
        .map(|task| Curve {
            label: if tasks.len() > 1 { format!("collector, grid: {task}") } else { "collector, grid".to_string() },
            points: sweep
                .iterations
                .iter()
                .filter(|r| &r.task == task)
                .map(|r| {
                    (f64::from(r.iteration), r.success_rate.mean, r.success_rate.mean - r.success_rate.std, r.success_rate.mean + r.success_rate.std)
                })
                .collect(),
            dashed: false,
        })
        .collect();
    let plot = success_plot(&format!("collector success, mean ± sample std over {} run seeds", sweep.seeds.len()), &curves, &[], iterations);
    let mut body = markdown_to_html(&sweep.markdown(), "");
    body.insert_str(body.find("</p>").map_or(0, |k| k + 5), &plot);
    body.push_str("<h2>The runs</h2>\n<ul>\n");
    for (seed, run) in sweep.seeds.iter().zip(&sweep.runs) {
        let relative = run.strip_prefix(root).unwrap_or(run);
        let _ = writeln!(body, "<li><a href=\"{}/report.html\">seed {seed}</a></li>", escape(&relative.to_string_lossy()));
    }
    body.push_str("</ul>\n");
    let _ = writeln!(body, "<h2>Settings</h2>\n<pre>{}</pre>", escape(&sweep.config.to_toml()));
    page("seed2scale sweep", &body)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_tables_headings_and_code_become_html_escaped() {
        let html = markdown_to_html("# a <run>\n\ntext with `code & more`\n\n| a | b |\n|---|---|\n| 1 | <2> |\n![x](y.svg)\n", "<svg/>");
        assert!(html.contains("<h1>a &lt;run&gt;</h1>"), "{html}");
        assert!(html.contains("<p>text with <code>code &amp; more</code></p>"), "{html}");
        assert!(html.contains("<tr><th>a</th><th>b</th></tr>\n<tr><td>1</td><td>&lt;2&gt;</td></tr>"), "{html}");
        assert!(!html.contains("---"), "{html}");
        assert!(html.contains("<svg/>"), "{html}");
    }

    #[test]
    fn the_plot_draws_each_curve_with_its_band() {
        let curve = Curve { label: "c <1>".into(), points: vec![(0.0, 0.1, 0.05, 0.2), (1.0, 0.5, 0.4, 0.6)], dashed: false };
        let marker = Curve { label: "held-out".into(), points: vec![(1.0, 0.3, 0.2, 0.4)], dashed: false };
        let svg = success_plot("t", &[curve], &[marker], 2);
        assert_eq!(svg.matches("<polygon").count(), 1);
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert_eq!(svg.matches("<circle").count(), 2);
        assert!(svg.contains("c &lt;1&gt;") && svg.contains("held-out"));
    }

    #[test]
    fn frames_are_put_side_by_side_row_by_row() {
        let a = Image::new(1, 2, vec![1, 1, 1, 2, 2, 2]);
        let b = Image::new(1, 2, vec![3, 3, 3, 4, 4, 4]);
        let joined = side_by_side(&[a, b]).unwrap();
        assert_eq!((joined.width, joined.height), (2, 2));
        assert_eq!(joined.rgb, vec![1, 1, 1, 3, 3, 3, 2, 2, 2, 4, 4, 4]);
        assert!(side_by_side(&[Image::new(1, 1, vec![0; 3]), Image::new(1, 2, vec![0; 6])]).is_none());
    }
}
