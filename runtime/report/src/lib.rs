//! `outcore report`: one self-contained HTML page (inline SVG, no scripts, no network) with
//! the paper's figures drawn from a run's statistics (`--stats`), its trace (`--trace`) and
//! the results of `tests/bench/scaling.py`:
//!
//! - Figure 5: execution time per kernel on each processor;
//! - Figure 6: processor utilisation over time, cache hit rate over time, storage reads over
//!   time;
//! - Figure 7: render time against scene size under a memory limit, outcore against the
//!   memory-mapped baseline, and outcore without the limit where the results have such runs;
//! - Figure 8 (bottom): throughput against samples per pixel.
//!
//! Every figure is a `<figure id="figN...">` holding one `<svg>`; a figure whose input was
//! not given says which file would provide it.

use outcore_stats::RunStats;
use plotters::prelude::*;
use serde_json::Value;
use std::collections::BTreeMap;

/// Names of trace spans that are phases inside a GPU task's kernel span (not counted again
/// as busy time).
const PHASES: [&str; 4] = [
    "upload chunk",
    "upload items",
    "dispatch + compaction",
    "readback",
];
/// Time bins of the over-time figures.
const BINS: usize = 60;
const SIZE: (u32, u32) = (760, 340);

/// What the page is made from.
pub struct Inputs<'a> {
    /// The statistics of a run.
    pub stats: &'a RunStats,
    /// Its Chrome trace, if recorded.
    pub trace: Option<&'a Value>,
    /// Results of `tests/bench/scaling.py`, if any.
    pub bench: Option<&'a Value>,
}

/// One figure: its element id, caption, and the SVG or why it could not be drawn.
pub struct Figure {
    /// Element id (`fig5`, `fig6-utilisation`, ...), also a file stem for `--svg-dir`.
    pub id: &'static str,
    /// Caption.
    pub title: &'static str,
    /// The plot, or the input it lacks.
    pub svg: Result<String, String>,
}

/// The report page.
pub fn html(inputs: &Inputs<'_>) -> Result<String, String> {
    let figures: Vec<String> = figures(inputs)?
        .into_iter()
        .map(|f| figure(f.id, f.title, f.svg))
        .collect();
    Ok(page(inputs.stats, &figures.concat()))
}

/// Every figure of the page.
pub fn figures(inputs: &Inputs<'_>) -> Result<Vec<Figure>, String> {
    let spans = inputs.trace.map(Spans::parse).transpose()?;
    let figure = |id, title, svg| Figure { id, title, svg };
    let mut figures = Vec::new();
    figures.push(figure(
        "fig5",
        "Figure 5: execution time per kernel and processor",
        fig5(inputs.stats, spans.as_ref()),
    ));
    let need_trace = || Err("record a trace (--trace FILE) and pass it with --trace".to_string());
    let s = spans.as_ref();
    figures.push(figure(
        "fig6-utilisation",
        "Figure 6: processor utilisation over time",
        s.map_or_else(need_trace, fig6_utilisation),
    ));
    figures.push(figure(
        "fig6-cache",
        "Figure 6: static-data cache hit rate over time",
        s.map_or_else(need_trace, fig6_cache),
    ));
    figures.push(figure(
        "fig6-reads",
        "Figure 6: storage reads over time",
        s.map_or_else(need_trace, fig6_reads),
    ));
    let need_bench = || Err("pass the results of tests/bench/scaling.py with --bench".to_string());
    figures.push(figure(
        "fig7",
        "Figure 7: render time against scene size under a memory limit",
        inputs.bench.map_or_else(need_bench, fig7),
    ));
    figures.push(figure(
        "fig8",
        "Figure 8: throughput against samples per pixel",
        inputs.bench.map_or_else(need_bench, fig8),
    ));
    Ok(figures)
}

fn figure(id: &str, title: &str, svg: Result<String, String>) -> String {
    let body = match svg {
        Ok(svg) => svg,
        Err(why) => format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"60\"><text x=\"10\" y=\"35\" font-family=\"sans-serif\" font-size=\"14\">Not drawn: {}</text></svg>",
            SIZE.0,
            escape(&why)
        ),
    };
    format!(
        "<figure id=\"{id}\">{body}<figcaption>{}</figcaption></figure>\n",
        escape(title)
    )
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn page(stats: &RunStats, figures: &str) -> String {
    let c = &stats.cache;
    let (hits, misses) = (c.hits as f64, c.misses as f64);
    let rows = [
        ("wall time", format!("{:.2} s", stats.wall_seconds)),
        (
            "processors",
            format!(
                "{} CPU threads, {} GPUs",
                stats.processors.cpu_threads, stats.processors.gpus
            ),
        ),
        (
            "RAM cache",
            format!(
                "{:.0} MB budget, {:.0} MB peak, {} hits, {} misses ({:.1} % hits), {} evictions",
                c.ram_budget_bytes as f64 / 1e6,
                c.peak_resident_bytes as f64 / 1e6,
                c.hits,
                c.misses,
                100.0 * hits / (hits + misses).max(1.0),
                c.evictions
            ),
        ),
        (
            "storage",
            format!(
                "{:.1} MB read ({:.2} x the static data), {:.2} s reading",
                c.storage_bytes_read as f64 / 1e6,
                stats.static_data.storage_bytes_read_per_data_byte,
                c.load_seconds
            ),
        ),
    ];
    let table: String = rows
        .iter()
        .map(|(k, v)| format!("<tr><th>{}</th><td>{}</td></tr>", escape(k), escape(v)))
        .collect();
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>outcore report</title>\n<style>body{{font-family:sans-serif;max-width:800px;margin:2em auto;color:#222}}figure{{margin:2em 0}}figcaption{{font-size:0.9em;color:#555}}th{{text-align:left;padding-right:1em}}</style></head>\n<body><h1>outcore report</h1>\n<table>{table}</table>\n{figures}</body></html>\n"
    )
}

/// A trace's spans per processor track.
struct Spans {
    /// Track id -> name.
    tracks: BTreeMap<u64, String>,
    /// (track, name, start s, duration s, bytes read).
    spans: Vec<(u64, String, f64, f64, Option<f64>)>,
    end: f64,
}

impl Spans {
    fn parse(trace: &Value) -> Result<Spans, String> {
        let events = trace["traceEvents"]
            .as_array()
            .ok_or("the trace has no traceEvents array")?;
        let mut tracks = BTreeMap::new();
        let mut spans = Vec::new();
        let mut end: f64 = 0.0;
        for e in events {
            let tid = e["tid"].as_u64().unwrap_or(0);
            match e["ph"].as_str() {
                Some("M") => {
                    tracks.insert(tid, e["args"]["name"].as_str().unwrap_or("?").to_owned());
                }
                Some("X") => {
                    let start = e["ts"].as_f64().unwrap_or(0.0) * 1e-6;
                    let dur = e["dur"].as_f64().unwrap_or(0.0) * 1e-6;
                    end = end.max(start + dur);
                    let name = e["name"].as_str().unwrap_or("?").to_owned();
                    spans.push((tid, name, start, dur, e["args"]["bytes"].as_f64()));
                }
                _ => {}
            }
        }
        Ok(Spans { tracks, spans, end })
    }

    fn track_name(&self, tid: u64) -> String {
        self.tracks
            .get(&tid)
            .cloned()
            .unwrap_or_else(|| format!("track {tid}"))
    }

    /// Adds `f(span)` into time bins in proportion to overlap (or at the span's start when
    /// `at_start`).
    fn binned(
        &self,
        keep: impl Fn(&str, u64) -> bool,
        value: impl Fn(f64, Option<f64>) -> f64,
        at_start: bool,
    ) -> Vec<f64> {
        let width = (self.end / BINS as f64).max(1e-9);
        let mut bins = vec![0.0; BINS];
        for (tid, name, start, dur, bytes) in &self.spans {
            if !keep(name, *tid) {
                continue;
            }
            if at_start {
                let b = ((start / width) as usize).min(BINS - 1);
                bins[b] += value(*dur, *bytes);
                continue;
            }
            let (s, e) = (*start, start + dur);
            let (first, last) = ((s / width) as usize, ((e / width) as usize).min(BINS - 1));
            for (b, bin) in bins
                .iter_mut()
                .enumerate()
                .take(last + 1)
                .skip(first.min(BINS - 1))
            {
                let (lo, hi) = (b as f64 * width, (b + 1) as f64 * width);
                let overlap = (e.min(hi) - s.max(lo)).max(0.0);
                *bin += value(overlap, *bytes);
            }
        }
        bins
    }
}

type DrawResult<T> = Result<T, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("drawing failed: {e:?}")
}

fn fig5(stats: &RunStats, spans: Option<&Spans>) -> DrawResult<String> {
    // Per (kernel, processor) seconds: per track from the trace, else per kind from stats.
    let mut cells: BTreeMap<(String, String), f64> = BTreeMap::new();
    let mut kernels: Vec<String> = Vec::new();
    let mut procs: Vec<String> = Vec::new();
    if let Some(s) = spans {
        for (tid, name, _, dur, _) in &s.spans {
            if PHASES.contains(&name.as_str()) || name.ends_with(" chunk") {
                continue;
            }
            let p = s.track_name(*tid);
            *cells.entry((name.clone(), p.clone())).or_default() += dur;
            if !kernels.contains(name) {
                kernels.push(name.clone());
            }
            if !procs.contains(&p) {
                procs.push(p);
            }
        }
    } else {
        for (name, k) in &stats.kernels {
            kernels.push(name.clone());
            for (kind, on) in [("cpu", &k.cpu), ("gpu", &k.gpu)] {
                let t = on.execute_seconds;
                if t > 0.0 {
                    *cells.entry((name.clone(), kind.to_owned())).or_default() += t;
                    if !procs.iter().any(|p| p == kind) {
                        procs.push(kind.to_owned());
                    }
                }
            }
        }
    }
    if kernels.is_empty() {
        return Err("the run executed no tasks".into());
    }
    procs.sort();
    let top = cells.values().cloned().fold(0.0, f64::max).max(1e-6) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let n = kernels.len();
        let names = kernels.clone();
        let mut chart = ChartBuilder::on(&root)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..n as f64, 0f64..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - x.floor() - 0.5).abs() < 1e-6 {
                    names.get(i).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("execute seconds")
            .draw()
            .map_err(err)?;
        let w = 0.8 / procs.len() as f64;
        for (j, p) in procs.iter().enumerate() {
            let color = Palette99::pick(j).to_rgba();
            let bars: Vec<Rectangle<(f64, f64)>> = kernels
                .iter()
                .enumerate()
                .map(|(i, k)| {
                    let v = cells.get(&(k.clone(), p.clone())).copied().unwrap_or(0.0);
                    let x0 = i as f64 + 0.1 + j as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w, v)], color.filled())
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(err)?
                .label(p.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled())
                });
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

fn line_chart(
    series: &[(String, Vec<(f64, f64)>)],
    x_desc: &str,
    y_desc: &str,
    y_max: f64,
    end: f64,
) -> DrawResult<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..end.max(1e-6), 0f64..y_max.max(1e-6))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .draw()
            .map_err(err)?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

fn bin_centres(s: &Spans, values: Vec<f64>) -> Vec<(f64, f64)> {
    let width = s.end / BINS as f64;
    values
        .into_iter()
        .enumerate()
        .map(|(i, v)| ((i as f64 + 0.5) * width, v))
        .collect()
}

fn fig6_utilisation(s: &Spans) -> DrawResult<String> {
    let width = (s.end / BINS as f64).max(1e-9);
    let series: Vec<(String, Vec<(f64, f64)>)> = s
        .tracks
        .keys()
        .map(|&tid| {
            let busy = s.binned(
                |n, t| t == tid && !PHASES.contains(&n),
                |d, _| d / width,
                false,
            );
            (s.track_name(tid), bin_centres(s, busy))
        })
        .collect();
    line_chart(&series, "seconds", "busy fraction", 1.05, s.end)
}

fn fig6_cache(s: &Spans) -> DrawResult<String> {
    let hits = s.binned(|n, _| n == "acquire chunk", |_, _| 1.0, true);
    let misses = s.binned(|n, _| n == "read chunk", |_, _| 1.0, true);
    let rate: Vec<(f64, f64)> = bin_centres(s, hits.clone())
        .into_iter()
        .zip(misses)
        .filter(|((_, h), m)| h + m > 0.0)
        .map(|((t, h), m)| (t, h / (h + m)))
        .collect();
    if rate.is_empty() {
        return Err("no task of this run used static data".into());
    }
    line_chart(
        &[("hit rate".into(), rate)],
        "seconds",
        "hits / pins",
        1.05,
        s.end,
    )
}

fn fig6_reads(s: &Spans) -> DrawResult<String> {
    let width = (s.end / BINS as f64).max(1e-9);
    let mb = s.binned(
        |n, _| n == "read chunk" || n == "prefetch chunk",
        |_, b| b.unwrap_or(0.0) / 1e6 / width,
        true,
    );
    let top = mb.iter().cloned().fold(0.0, f64::max) * 1.1;
    line_chart(
        &[("storage reads".into(), bin_centres(s, mb))],
        "seconds",
        "MB/s read (tasks and prefetches)",
        top.max(1.0),
        s.end,
    )
}

/// A named series of points, and those of its points that are lower bounds.
type BoundedSeries = (String, Vec<(f64, f64)>, Vec<(f64, f64)>);

/// A log axis's tick value with at most three significant digits and no float noise
/// (`0.30000000000000004` is `0.3`).
fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

fn log_chart(
    series: &[BoundedSeries],
    x: (f64, f64),
    y: (f64, f64),
    x_desc: &str,
    y_desc: &str,
) -> DrawResult<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x.0..x.1).log_scale(), (y.0..y.1).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .draw()
            .map_err(err)?;
        for (i, (name, pts, lower_bounds)) in series.iter().enumerate() {
            // Palette99's third colour is a yellow that a thin line on white hides.
            let color = Palette99::pick(if i >= 2 { i + 1 } else { i }).to_rgba();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(err)?;
            // Runs stopped before the end: their time is a lower bound (hollow, with "+").
            chart
                .draw_series(
                    lower_bounds
                        .iter()
                        .map(|&p| Circle::new(p, 6, color.stroke_width(2))),
                )
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

fn fig7(bench: &Value) -> DrawResult<String> {
    let rows = bench["scaling"]
        .as_array()
        .filter(|r| !r.is_empty())
        .ok_or("the benchmark results have no scaling rows")?;
    let limit = bench["limit_bytes"].as_f64().unwrap_or(1.0);
    let mut series = Vec::new();
    let (mut lo, mut hi) = (f64::MAX, 0f64);
    for (key, label) in [
        ("outcore", "outcore"),
        ("incore", "incore (mmap baseline)"),
        (
            "outcore_in_memory",
            "outcore, no limit, cache holds the scene",
        ),
    ] {
        let (mut done, mut stopped) = (Vec::new(), Vec::new());
        for r in rows {
            let x = r["data_bytes"].as_f64().unwrap_or(0.0) / limit;
            let t = r[key]["wall_s"].as_f64().unwrap_or(0.0);
            if x <= 0.0 || t <= 0.0 {
                continue;
            }
            lo = lo.min(t);
            hi = hi.max(t);
            if r[key]["finished"].as_bool().unwrap_or(true) {
                done.push((x, t));
            } else {
                stopped.push((x, t));
            }
        }
        let mut all = done.clone();
        all.extend(&stopped);
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The in-memory runs are optional (`scaling.py --in-memory-sizes`).
        if !all.is_empty() || key != "outcore_in_memory" {
            series.push((label.to_owned(), all, stopped));
        }
    }
    let xs: Vec<f64> = rows
        .iter()
        .filter_map(|r| r["data_bytes"].as_f64())
        .map(|b| b / limit)
        .collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::MAX, 0f64), |(a, b), &x| (a.min(x), b.max(x)));
    log_chart(
        &series,
        (x0 / 1.5, x1 * 1.5),
        (lo / 1.5, hi * 1.5),
        "scene data / memory limit",
        "render seconds (hollow: stopped, at least)",
    )
}

fn fig8(bench: &Value) -> DrawResult<String> {
    let rows = bench["spp_sweep"]
        .as_array()
        .filter(|r| !r.is_empty())
        .ok_or("the benchmark results have no spp sweep")?;
    // One series per cap on paths in flight.
    let mut by_cap: BTreeMap<u64, Vec<(f64, f64)>> = BTreeMap::new();
    for r in rows {
        let (Some(spp), Some(rays), Some(wall)) =
            (r["spp"].as_f64(), r["rays"].as_f64(), r["wall_s"].as_f64())
        else {
            continue;
        };
        if wall > 0.0 {
            let cap = r["in_flight"].as_u64().unwrap_or(0);
            by_cap
                .entry(cap)
                .or_default()
                .push((spp, rays / wall / 1e6));
        }
    }
    let pts: Vec<(f64, f64)> = by_cap.values().flatten().copied().collect();
    if pts.is_empty() {
        return Err("the spp sweep has no complete rows".into());
    }
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, 0f64), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = pts
        .iter()
        .fold((f64::MAX, 0f64), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let series: Vec<BoundedSeries> = by_cap
        .into_iter()
        .map(|(cap, mut pts)| {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let name = match cap {
                0 => "outcore".to_owned(),
                n => format!("outcore, {n} paths in flight"),
            };
            (name, pts, Vec::new())
        })
        .collect();
    log_chart(
        &series,
        (x0 / 1.5, x1 * 1.5),
        (y0 / 1.5, y1 * 1.5),
        "samples per pixel",
        "Mrays/s",
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn tick_labels_have_no_float_noise() {
        assert_eq!(tick_label(0.1 + 0.2), "0.3");
        assert_eq!(tick_label(1000.0), "1000");
        assert_eq!(tick_label(12.5), "12.5");
        assert_eq!(tick_label(0.0123), "0.0123");
    }

    #[test]
    fn missing_inputs_are_named_not_fatal() {
        let stats = json!({"version": outcore_stats::STATS_VERSION,
                           "kernels": {"k": {"cpu": {"execute_seconds": 1.5}, "gpu": {"execute_seconds": 0.5}}},
                           "cache": {}, "processors": {}, "static_data": {}});
        let stats = RunStats::from_json(stats).unwrap();
        let page = html(&Inputs {
            stats: &stats,
            trace: None,
            bench: None,
        })
        .unwrap();
        assert_eq!(page.matches("<figure").count(), 6);
        assert_eq!(
            page.matches("Not drawn").count(),
            5,
            "only Figure 5 can be drawn"
        );
        assert!(page.contains("--trace") && page.contains("scaling.py"));
    }

    #[test]
    fn figure_7_draws_in_memory_runs_only_where_the_results_have_them() {
        let row = |tris: f64, bytes: f64, t: f64| {
            json!({"triangles": tris, "data_bytes": bytes,
                   "outcore": {"wall_s": t, "finished": true},
                   "incore": {"wall_s": 3.0 * t, "finished": true}})
        };
        let mut bench = json!({"limit_bytes": 1u64 << 30,
                               "scaling": [row(4e6, 8e7, 4.0), row(2.2e8, 4.3e9, 11.0)]});
        let label = "outcore, no limit, cache holds the scene";
        assert!(!fig7(&bench).unwrap().contains(label));
        bench["scaling"][1]["outcore_in_memory"] = json!({"wall_s": 9.5, "finished": true});
        let svg = fig7(&bench).unwrap();
        assert!(
            svg.contains(label),
            "no legend entry for the in-memory runs"
        );
    }

    #[test]
    fn binning_splits_spans_by_overlap() {
        let trace = json!({"traceEvents": [
            {"ph": "M", "tid": 0, "args": {"name": "cpu 0"}},
            {"ph": "X", "tid": 0, "name": "k", "ts": 0.0, "dur": 30.0e6, "args": {}},
            {"ph": "X", "tid": 0, "name": "k", "ts": 30.0e6, "dur": 30.0e6, "args": {}}
        ]});
        let s = Spans::parse(&trace).unwrap();
        let busy = s.binned(|_, _| true, |d, _| d, false);
        assert_eq!(busy.len(), BINS);
        assert!(busy.iter().all(|&b| (b - 1.0).abs() < 1e-9), "{busy:?}");
    }
}
