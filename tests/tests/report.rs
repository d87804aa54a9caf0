//! `outcore report`: the page for a real render (statistics and trace) and a benchmark
//! result file, opened in headless Chromium: it must load without console errors and show
//! every figure as an SVG plot.

use outcore_tests::{outcore, scratch, write_json};
use serde_json::json;
use std::path::PathBuf;
use std::process::Command;

/// Debian's Chromium, or `$CHROMIUM`. CI installs it; elsewhere the test says it did not run.
fn chromium() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("CHROMIUM").map(PathBuf::from),
        Some("/usr/bin/chromium".into()),
        Some("/usr/bin/chromium-browser".into()),
    ];
    let found = candidates.into_iter().flatten().find(|p| p.is_file());
    if found.is_none() {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but no Chromium (apt-get install chromium)"
        );
        eprintln!("report page test: no Chromium on this machine; not run (CI runs it)");
    }
    found
}

#[test]
fn the_report_loads_in_a_browser_with_every_figure() {
    let Some(browser) = chromium() else { return };
    let dir = scratch("report");
    let (stats, trace, page) = (
        dir.join("stats.json"),
        dir.join("trace.json"),
        dir.join("report.html"),
    );
    let o = outcore(&[
        "render",
        "--spp",
        "1",
        "--gpus",
        "0",
        "--out",
        dir.join("r.exr").to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The shape tests/bench/scaling.py writes.
    let bench = write_json(
        &dir,
        "bench.json",
        &json!({
            "limit_bytes": 1u64 << 30,
            "scaling": [
                {"triangles": 1000000, "data_bytes": 72e6, "outcore": {"wall_s": 0.4, "finished": true}, "incore": {"wall_s": 0.2, "finished": true}},
                {"triangles": 64000000, "data_bytes": 4.2e9, "outcore": {"wall_s": 20.0, "finished": true}, "outcore_in_memory": {"wall_s": 15.0, "finished": true}, "incore": {"wall_s": 240.0, "finished": false}}
            ],
            "spp_sweep": [{"spp": 4, "rays": 1e6, "wall_s": 2.0}, {"spp": 64, "rays": 1.6e7, "wall_s": 10.0}]
        }),
    );
    let o = outcore(&[
        "report",
        stats.to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
        "--bench",
        bench.to_str().unwrap(),
        "--out",
        page.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Refuses to overwrite without --force.
    let again = outcore(&[
        "report",
        stats.to_str().unwrap(),
        "--out",
        page.to_str().unwrap(),
    ]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));

    let out = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", dir.join("profile").display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("run Chromium");
    let dom = String::from_utf8_lossy(&out.stdout);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "Chromium failed: {log}");
    let console: Vec<&str> = log.lines().filter(|l| l.contains("CONSOLE")).collect();
    assert!(console.is_empty(), "console messages: {console:?}");
    for id in [
        "fig5",
        "fig6-utilisation",
        "fig6-cache",
        "fig6-reads",
        "fig7",
        "fig8",
    ] {
        let at = dom
            .find(&format!("<figure id=\"{id}\">"))
            .unwrap_or_else(|| panic!("figure {id} missing from the loaded page"));
        let fig = &dom[at..at + dom[at..].find("</figure>").unwrap()];
        assert!(fig.contains("<svg"), "{id} has no SVG");
        assert!(!fig.contains("Not drawn"), "{id} was not drawn: {fig:.300}");
        // A plot, not an empty frame: lines or bars.
        assert!(
            fig.contains("<polyline") || fig.contains("<rect"),
            "{id} has no plotted data"
        );
    }
}
