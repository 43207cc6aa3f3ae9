//! The dashboard in a real headless Chromium (Debian's `chromium` and `chromium-driver`,
//! installed by .ci/run), driven over WebDriver against the real `felis serve` on loopback.
mod common;
use common::{browser, free_port, Server};
use fantoccini::key::Key;
use fantoccini::{Client, Locator};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Every wait in this test gives up after this long.
const TIMEOUT: Duration = Duration::from_secs(20);

/// `felis serve` on a fixed loopback port (fixed so that a restart comes back on it).
fn serve(port: u16, rec_dir: &Path) -> Server {
    let rerun_port = free_port().to_string();
    let viewer_port = free_port().to_string();
    Server::start_on(
        &format!("127.0.0.1:{port}"),
        &[
            "--rerun-port",
            &rerun_port,
            "--viewer-port",
            &viewer_port,
            "--recordings-dir",
            rec_dir.to_str().unwrap(),
        ],
    )
}

/// Poll `f` until it returns Some, or fail naming `what`.
async fn until<T, F: std::future::Future<Output = Option<T>>>(
    what: &str,
    f: impl FnMut() -> F,
) -> T {
    browser::until(what, TIMEOUT, f).await
}

async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, vec![]).await.expect(script)
}

/// An element's rendered text, in one script call: parts of the page are re-rendered as
/// data comes, so an element found by one call can be stale by the next.
async fn text(c: &Client, css: &str) -> String {
    let v = c
        .execute(
            "const e = document.querySelector(arguments[0]); return e ? e.innerText : null",
            vec![json!(css)],
        )
        .await
        .unwrap();
    v.as_str()
        .unwrap_or_else(|| panic!("no element {css}"))
        .trim()
        .to_string()
}

/// Pause the server and check that the page shows its state, then resume: the stick
/// figure's hip, knees, ankles and toes where the state's points map to at the page's
/// scale (centred between the support and the hip, ground 24 px above the bottom), the
/// phases and synergies of the state, the gait table of `/api/metrics`.
async fn shows_the_servers_state(c: &Client, server: &Server) {
    server.ok("POST", "/api/pause", json!({}));
    let s = server.get("/api/state");
    let step = s["step"].as_u64().unwrap();
    until("the page to draw the paused state", || async {
        (js(c, "return drawnStep").await.as_u64() == Some(step)).then_some(())
    })
    .await;
    let scale = js(c, "return scale").await.as_f64().unwrap();
    let size = js(
        c,
        "const c = document.getElementById('figure'); return [c.width, c.height]",
    )
    .await;
    let (w, h) = (size[0].as_f64().unwrap(), size[1].as_f64().unwrap());
    let f = &s["figure"];
    let xy = |p: &Value| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
    let cx = 0.5 * (xy(&f["support"]).0 + xy(&f["hip"]).0);
    let ground = f["ground_y"].as_f64().unwrap();
    let px = |p: &Value| {
        let (x, y) = xy(p);
        [w / 2.0 + (x - cx) * scale, h - 24.0 - (y - ground) * scale]
    };
    // (name, pixel, colours any of which must be within 3 px)
    let rgb = |hex: u32| [(hex >> 16) as u8, (hex >> 8) as u8, hex as u8];
    let (trunk, green) = (rgb(0x444444), rgb(0x2ca02c));
    let mut probes = Vec::new();
    // The toe's disc: filled green in contact, white (opaque) in the air.
    let toe_fill = |leg: &str| {
        if s["legs"][leg]["contact"] == true {
            green
        } else {
            [255, 255, 255]
        }
    };
    let (left, right) = (rgb(0x1f77b4), rgb(0xd62728));
    // The right leg is drawn over the left (line 4 px wide, toe disc of radius 6): where it
    // passes within reach of a left-leg probe, its colours may show there instead.
    let r: Vec<[f64; 2]> = (0..4).map(|i| px(&f["legs"]["right"][i])).collect();
    let dist = |p: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy).max(1e-9))
            .clamp(0.0, 1.0);
        ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
    };
    let under_right = |p: [f64; 2]| {
        let mut c = Vec::new();
        if (0..3).any(|i| dist(p, r[i], r[i + 1]) <= 3.0 + 2.0 + 1.0) {
            c.push(right);
        }
        if dist(p, r[3], r[3]) <= 3.0 + 7.0 {
            c.extend([right, toe_fill("right"), green]);
        }
        c
    };
    for (leg, colour) in [("left", left), ("right", right)] {
        let p = &f["legs"][leg];
        for (part, i, own) in [
            ("knee", 1, colour),
            ("ankle", 2, colour),
            ("toe", 3, toe_fill(leg)),
        ] {
            let at = px(&p[i]);
            let mut colours = vec![own];
            if leg == "left" {
                colours.extend(under_right(at));
            }
            probes.push((format!("{leg} {part}"), at, colours));
        }
    }
    let hip = px(&f["hip"]);
    probes.push(("hip".into(), hip, vec![trunk, left, right]));
    let points: Vec<[f64; 2]> = probes.iter().map(|p| p.1).collect();
    // A control: 60 px above the hip there is no part of the figure.
    let above = [hip[0], hip[1] - 60.0];
    let near = js(
        c,
        &format!(
            "const g = document.getElementById('figure').getContext('2d');
             return {}.map(([x, y]) => Array.from(g.getImageData(Math.round(x) - 3, Math.round(y) - 3, 7, 7).data));",
            json!([points, vec![above]].concat())
        ),
    )
    .await;
    let has = |data: &Value, colour: [u8; 3]| {
        data.as_array().unwrap().chunks(4).any(|px| {
            px[3].as_u64() == Some(255)
                && (0..3).all(|i| (px[i].as_i64().unwrap() - colour[i] as i64).abs() <= 12)
        })
    };
    for (i, (name, at, colours)) in probes.iter().enumerate() {
        assert!(
            colours.iter().any(|&col| has(&near[i], col)),
            "step {step}: no {colours:?} within 3 px of the {name} at {at:?}"
        );
    }
    let control = &near[probes.len()];
    for col in [trunk, left, right] {
        assert!(!has(control, col), "the figure reaches 60 px above the hip");
    }
    limbs_lie_where_the_state_puts_them(c, step, &f["legs"], [left, right], &px, &dist).await;
    for leg in ["left", "right"] {
        let l = &s["legs"][leg];
        assert_eq!(
            text(c, &format!("#ls-{leg} .phase")).await,
            l["phase"],
            "{leg} phase"
        );
        let syn: Vec<&str> = l["synergies"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let want = if syn.is_empty() {
            "–".to_string()
        } else {
            syn.join(" ")
        };
        assert_eq!(
            text(c, &format!("#ls-{leg} .syn")).await,
            want,
            "{leg} synergies"
        );
    }
    // The table refreshes every second: wait for the paused metrics, then each cell is
    // the server's figure at the table's precision.
    let m = server.get("/api/metrics");
    let t = m["t"].as_f64().unwrap();
    until("the gait table of the paused metrics", || async {
        (js(c, "return shownMetricsT").await.as_f64() == Some(t)).then_some(())
    })
    .await;
    for leg in ["left", "right"] {
        let sum = &m["legs"][leg];
        // Two steps at least: a spread to show.
        assert!(sum["steps"].as_u64().unwrap() > 1, "{m}");
        let row = text(c, &format!("#m-{leg}")).await;
        let cells: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cells.len(), 8, "{row}");
        assert_eq!(cells[1], sum["steps"].to_string(), "{leg} steps");
        for (cell, (key, factor, digits)) in cells[2..].iter().zip([
            ("stance_s", 1.0, 3),
            ("swing_s", 1.0, 3),
            ("period_s", 1.0, 3),
            ("duty", 1.0, 2),
            ("aep_m", 100.0, 1),
            ("pep_m", 100.0, 1),
        ]) {
            // mean±SD: both the server's, at the table's precision.
            let (mean, sd) = cell
                .split_once('±')
                .unwrap_or_else(|| panic!("{leg} {key}: no SD in {cell}"));
            for (shown, want) in [(mean, &sum[key]), (sd, &sum["sd"][key])] {
                let want = want.as_f64().unwrap() * factor;
                let shown: f64 = shown.parse().unwrap();
                assert!(
                    (shown - want).abs() <= 0.5 * 10f64.powi(-digits) + 1e-9,
                    "{leg} {key}: shown {cell}, server {want}"
                );
            }
        }
    }
    let summary = text(c, "#m-summary").await;
    let shown: f64 = summary
        .strip_prefix("speed ")
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no speed in {summary:?}"));
    let want = m["speed_m_s"].as_f64().unwrap();
    assert!((shown - want).abs() <= 0.0005 + 1e-9, "{summary} vs {want}");
    server.ok("POST", "/api/resume", json!({}));
}

/// Each limb segment of each leg, drawn 4 px wide, at six points of its middle half: the
/// pixel on the line is the leg's own colour, and the pixels 6 px to either side are not,
/// so a limb drawn shifted, rotated or too long fails (a box probe cannot tell). Samples
/// within reach of another part (the other leg, the trunk, a toe disc, the same leg
/// folded back) are skipped; at least four must remain (10 of 36 at the worst moment
/// seen, the legs crossing).
async fn limbs_lie_where_the_state_puts_them(
    c: &Client,
    step: u64,
    legs: &Value,
    colours: [[u8; 3]; 2],
    px: &dyn Fn(&Value) -> [f64; 2],
    dist: &dyn Fn([f64; 2], [f64; 2], [f64; 2]) -> f64,
) {
    let pts: Vec<Vec<[f64; 2]>> = ["left", "right"]
        .iter()
        .map(|l| (0..4).map(|i| px(&legs[*l][i])).collect())
        .collect();
    let mut samples = Vec::new();
    for (l, leg) in pts.iter().enumerate() {
        let other = &pts[1 - l];
        for s in 0..3 {
            let (a, b) = (leg[s], leg[s + 1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = (dx * dx + dy * dy).sqrt();
            if len < 20.0 {
                continue;
            }
            let n = [-dy / len, dx / len];
            for t in [0.25, 0.35, 0.45, 0.55, 0.65, 0.75] {
                let p = [a[0] + t * dx, a[1] + t * dy];
                let clear = (0..3).all(|j| dist(p, other[j], other[j + 1]) > 12.0)
                    && (0..3)
                        .filter(|&j| j != s)
                        .all(|j| dist(p, leg[j], leg[j + 1]) > 12.0)
                    && dist(p, leg[3], leg[3]) > 16.0
                    && dist(p, other[3], other[3]) > 16.0
                    && dist(p, leg[0], leg[0]) > 12.0
                    && p[1] > 24.0;
                if clear {
                    let side = |k: f64| [p[0] + k * n[0], p[1] + k * n[1]];
                    samples.push((l, s, t, [p, side(6.0), side(-6.0)]));
                }
            }
        }
    }
    eprintln!(
        "step {step}: {} limb samples clear of other parts",
        samples.len()
    );
    assert!(
        samples.len() >= 4,
        "step {step}: only {} limb samples clear of other parts",
        samples.len()
    );
    let points: Vec<[f64; 2]> = samples.iter().flat_map(|s| s.3).collect();
    let got = js(
        c,
        &format!(
            "const g = document.getElementById('figure').getContext('2d');
             return {}.map(([x, y]) => Array.from(g.getImageData(Math.floor(x), Math.floor(y), 1, 1).data));",
            json!(points)
        ),
    )
    .await;
    let near = |px: &Value, colour: [u8; 3], tol: i64| {
        let v: Vec<i64> = px
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_i64().unwrap())
            .collect();
        v[3] > 0 && (0..3).all(|i| (v[i] - colour[i] as i64).abs() <= tol)
    };
    let names = ["left", "right"];
    for (k, (l, s, t, at)) in samples.iter().enumerate() {
        let (on, sides) = (&got[3 * k], [&got[3 * k + 1], &got[3 * k + 2]]);
        let what = format!(
            "step {step}: {} segment {s} at {t} ({:?})",
            names[*l], at[0]
        );
        assert!(
            near(on, colours[*l], 12),
            "{what}: {on} is not the leg's colour"
        );
        for side in sides {
            assert!(
                !near(side, colours[*l], 60),
                "{what}: the leg's colour 6 px aside ({side}): the limb is not where the state puts it"
            );
        }
    }
}

/// Fail at once, with the page's message, if the experiment's reset was refused (on a
/// loaded machine the server's 100 ms probe may find a set slower than real time).
async fn refused(c: &Client) {
    if let Some(e) = exp_error(c).await {
        panic!("the reset was refused: {e}");
    }
}

/// The message beside the experiment's controls, if one shows.
async fn exp_error(c: &Client) -> Option<String> {
    let script =
        "const e = document.getElementById('exp-error'); return e.hidden ? null : e.innerText";
    js(c, script).await.as_str().map(str::to_string)
}

/// Pick `name` and type `set` (one override a line) in the experiment group, reset, and
/// wait for the server to run it and the page to name it; the server's state.
async fn run_set(c: &Client, server: &Server, name: &str, set: &[&str]) -> Value {
    c.find(Locator::Id("exp-params"))
        .await
        .unwrap()
        .select_by_value(name)
        .await
        .unwrap();
    let field = c.find(Locator::Id("exp-set")).await.unwrap();
    field.clear().await.unwrap();
    field.send_keys(&set.join("\n")).await.unwrap();
    click(c, Locator::Id("exp-reset")).await;
    let running = format!("{name}+set");
    let s = until(&format!("the server to run {running}"), || async {
        refused(c).await;
        let s = server.get("/api/state");
        (s["params"] == running.as_str()).then_some(s)
    })
    .await;
    assert_eq!(s["set"], json!(set));
    let hash = &s["params_hash"].as_str().unwrap()[..8];
    let want = format!("{running} · {hash} · {}", set.join(", "));
    until("the page to name the running set", || async {
        (text(c, "#exp-running").await == want).then_some(())
    })
    .await;
    s
}

/// The experiment group: the embedded sets to pick from, the running set's line (name,
/// short hash, overrides); a set picked and an override typed run after Reset, and a bad
/// override is refused beside the control with the typed text kept. It ends on the
/// default set with an override of PB's own force (the run walks as without).
async fn picks_the_experiment(c: &Client, server: &Server) {
    let s = server.get("/api/state");
    let short = |s: &Value| s["params_hash"].as_str().unwrap()[..8].to_string();
    let want = format!("physio-p10 · {} · no overrides", short(&s));
    until("the running set's line", || async {
        (text(c, "#exp-running").await == want).then_some(())
    })
    .await;
    let sets = server.get("/api/sets");
    let names: Vec<Value> = sets["sets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].clone())
        .collect();
    let options = js(
        c,
        "return Array.from(document.querySelectorAll('#exp-params option')).map(o => o.value)",
    )
    .await;
    assert_eq!(options, json!(names));
    let value = |id: &str| {
        let script = format!("return document.getElementById('{id}').value");
        async move { js(c, &script).await }
    };
    assert_eq!(value("exp-params").await, "physio-p10");
    let fmax = || server.get("/api/params")["body"]["muscles"]["PB"]["fmax"]["value"].clone();
    let own = fmax();

    // Another set and a value: the server runs them, the page names them.
    let s = run_set(c, server, "physio-p9", &["body.muscles.PB.fmax=61"]).await;
    assert_eq!(fmax(), 61.0);

    // A bad path on the second line: refused beside the control, naming the line; the
    // text stays, the run goes on.
    let field = c.find(Locator::Id("exp-set")).await.unwrap();
    field.send_keys("\nbody.muscles.PB.fmaxx=60").await.unwrap();
    click(c, Locator::Id("exp-reset")).await;
    let err = until("the error beside the control", || async {
        exp_error(c).await
    })
    .await;
    assert!(
        err.contains("line 2 (set[1])") && err.contains("body.muscles.PB.fmaxx: no such parameter"),
        "{err}"
    );
    assert_eq!(
        value("exp-set").await,
        "body.muscles.PB.fmax=61\nbody.muscles.PB.fmaxx=60"
    );
    assert_eq!(server.get("/api/state")["params_hash"], s["params_hash"]);

    // Back to the default set, PB's own force as an override: the error goes.
    run_set(
        c,
        server,
        "physio-p10",
        &[&format!("body.muscles.PB.fmax={own}")],
    )
    .await;
    assert_eq!(fmax(), own);
    assert_eq!(
        js(c, "return document.getElementById('exp-error').hidden").await,
        true
    );
}

/// Click the element the locator finds.
async fn click(c: &Client, at: Locator<'_>) {
    c.find(at).await.unwrap().click().await.unwrap();
}

/// A fresh headless Chromium for the dashboard.
async fn browser(profile: &Path) -> (common::Proc, Client) {
    browser::browser(
        profile,
        &["--headless", "--disable-gpu", "--window-size=1400,1150"],
    )
    .await
}

fn out_dir() -> PathBuf {
    // CARGO_TARGET_TMPDIR is <target>/tmp: keep the artefacts beside it, in <target>/e2e.
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("../e2e/dashboard");
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_in_headless_chromium() {
    let started = Instant::now();
    let scratch = std::env::temp_dir().join(format!("felis-dashboard-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let rec_dir = scratch.join("recordings");
    std::fs::create_dir_all(&rec_dir).unwrap();
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut server = serve(port, &rec_dir);
    let (_driver, c) = browser(&scratch.join("profile")).await;

    c.goto(&format!("{base}/")).await.unwrap();
    assert_eq!(c.title().await.unwrap(), "Felis dashboard");
    until("the stream to connect", || async {
        (text(&c, "#conn").await == "connected").then_some(())
    })
    .await;
    // Everything the page loaded came from the Felis server, and nothing failed to load.
    let resources = js(
        &c,
        "return performance.getEntriesByType('resource').map(r => [r.name, r.transferSize])",
    )
    .await;
    let mut page_bytes = 0;
    for path in [
        "/",
        "/web/app.js",
        "/web/style.css",
        "/web/vendor/uplot/uPlot.iife.min.js",
        "/web/vendor/uplot/uPlot.min.css",
    ] {
        let r = ureq::get(&format!("{base}{path}")).call().unwrap();
        assert_eq!(r.header("cache-control"), Some("no-cache"));
        page_bytes += r.into_string().unwrap().len();
    }
    for r in resources.as_array().unwrap() {
        let name = r[0].as_str().unwrap();
        assert!(name.starts_with(&base), "the page fetched {name}");
    }
    assert_eq!(
        js(&c, "return typeof uPlot").await,
        "function",
        "uPlot loaded"
    );
    // Unknown API routes are still JSON 404s next to the page's routes.
    let (s, v) = server.call("GET", "/api/nope", None);
    assert_eq!((s, v["error"].as_str()), (404, Some("no such route")));

    // The Rerun link names the server's live stream.
    let rerun_url = server.get("/api/info")["rerun_url"]
        .as_str()
        .unwrap()
        .to_string();
    let cmd = until("the Rerun instructions", || async {
        let t = text(&c, "#rerun").await;
        t.contains("rerun --connect").then_some(t)
    })
    .await;
    assert!(cmd.contains(&rerun_url), "{cmd}");
    // ... and links to the Rerun web viewer the server hosts, which answers.
    let viewer_url = server.get("/api/info")["viewer_url"]
        .as_str()
        .expect("the server hosts a web viewer")
        .to_string();
    let href = js(&c, "return document.querySelector('#rerun-viewer').href").await;
    assert_eq!(href.as_str(), Some(viewer_url.as_str()));
    let page = ureq::get(&viewer_url)
        .call()
        .unwrap()
        .into_string()
        .unwrap();
    assert!(page.contains("re_viewer"), "the viewer page: {page:.200}");

    picks_the_experiment(&c, &server).await;

    // Walking: per leg an NPG phase and the active synergies.
    let walking = until("the model to walk", || async {
        let s = server.get("/api/state");
        (s["t"].as_f64().unwrap() > 2.0).then_some(s)
    })
    .await;
    assert_eq!(walking["fallen"], false);
    for leg in ["left", "right"] {
        let phase = text(&c, &format!("#ls-{leg} .phase")).await;
        assert!(phase == "E" || phase == "F", "{leg} phase {phase:?}");
        let syn = text(&c, &format!("#ls-{leg} .syn")).await;
        assert!(
            syn.split(' ')
                .all(|s| ["LO", "SW", "TD", "ST", "–"].contains(&s)),
            "{leg} synergies {syn:?}"
        );
    }

    // The Psi slider, moved with the keyboard: 10 steps of 0.01 from 0.25.
    let psi0 = walking["psi"].as_f64().unwrap();
    let slider = c.find(Locator::Id("psi")).await.unwrap();
    for _ in 0..10 {
        slider.send_keys(&Key::Right).await.unwrap();
    }
    let want = psi0 + 0.10;
    until("the server's Psi to follow the slider", || async {
        let p = server.get("/api/state")["psi"].as_f64().unwrap();
        ((p - want).abs() < 1e-9).then_some(())
    })
    .await;
    assert_eq!(text(&c, "#psi-value").await, format!("{want:.2}"));

    // A push on the pelvis with an edited impulse; the server reports it in the state,
    // and the page's log shows the step it applied at.
    let impulse = c.find(Locator::Id("impulse")).await.unwrap();
    impulse.clear().await.unwrap();
    impulse.send_keys("0.4").await.unwrap();
    click(&c, Locator::Css("[data-push=forward]")).await;
    let p = until("the server to report the push", || async {
        let p = server.get("/api/state")["perturbation"].clone();
        (!p.is_null()).then_some(p)
    })
    .await;
    assert_eq!(p["body"], "pelvis");
    assert_eq!(p["kind"], "impulse");
    assert_eq!(p["vector"], json!([0.4, 0.0]));
    let step = p["step"].as_u64().unwrap();
    until("the page to log the push", || async {
        text(&c, "#log")
            .await
            .contains(&format!(
                "push pelvis forward, 0.4 N s: applied at step {step}"
            ))
            .then_some(())
    })
    .await;

    // Pause, resume and the rate, each seen by the server.
    let state = || server.get("/api/state");
    click(&c, Locator::Id("pause")).await;
    until("the server to pause", || async {
        (state()["paused"] == true).then_some(())
    })
    .await;
    click(&c, Locator::Id("resume")).await;
    until("the server to resume", || async {
        (state()["paused"] == false).then_some(())
    })
    .await;
    let rate = c.find(Locator::Id("rate")).await.unwrap();
    rate.select_by_value("2").await.unwrap();
    until("rate 2", || async {
        (state()["rate"] == 2.0).then_some(())
    })
    .await;
    rate.select_by_value("1").await.unwrap();
    until("rate 1", || async {
        (state()["rate"] == 1.0).then_some(())
    })
    .await;

    // A bad input is shown, with the server's message, until dismissed.
    let name = c.find(Locator::Id("rec-name")).await.unwrap();
    name.clear().await.unwrap();
    name.send_keys("../x").await.unwrap();
    click(&c, Locator::Id("rec-start")).await;
    let err = until("the error to show", || async {
        let t = text(&c, "#errors").await;
        (!t.is_empty()).then_some(t)
    })
    .await;
    assert!(
        err.contains("422") && err.contains("field: name") && err.contains("1-64 characters"),
        "{err}"
    );
    click(&c, Locator::Css("#errors .error button")).await;
    assert_eq!(text(&c, "#errors").await, "");

    // Record for a moment, stop, and find it in the list with a download link.
    name.clear().await.unwrap();
    name.send_keys("dash_walk").await.unwrap();
    click(&c, Locator::Id("rec-start")).await;
    until("the server to record", || async {
        let s = server.get("/api/state");
        (s["recording"] == "dash_walk").then_some(())
    })
    .await;
    until("the list to show it in progress", || async {
        text(&c, "#recordings")
            .await
            .contains("dash_walk (recording")
            .then_some(())
    })
    .await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    click(&c, Locator::Id("rec-stop")).await;
    // One script call: the list is re-rendered on each refresh, so a found element can go
    // stale before a second call reads it.
    let href = until("the download link", || async {
        let v = js(
            &c,
            "const a = document.querySelector(\"#recordings a[href='/api/recordings/dash_walk']\");
             return a ? a.href : null",
        )
        .await;
        v.as_str().map(str::to_string)
    })
    .await;
    let rrd = ureq::get(&href).call().unwrap();
    assert_eq!(rrd.header("content-type"), Some("application/octet-stream"));
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut rrd.into_reader(), &mut bytes).unwrap();
    assert!(bytes.len() > 1000, "{} bytes", bytes.len());
    let listed = server.get("/api/recordings");
    assert_eq!(listed["recordings"][0]["name"], "dash_walk", "{listed}");
    assert_eq!(listed["current"], Value::Null);

    // Paused twice, a few steps apart, the page shows the server's state: the figure
    // drawn where the state puts the body, the phases, synergies and gait table equal.
    // Past the metrics' 5 s warm-up by two steps at least, so the table has a spread.
    server.wait_sim(8.0);
    for _ in 0..2 {
        tokio::time::sleep(Duration::from_millis(1500)).await;
        shows_the_servers_state(&c, &server).await;
    }

    // Let the scrolling plots fill a few seconds before the picture.
    until("5 s of plotted data", || async {
        let span = js(
            &c,
            "return buf.t.length ? buf.t[buf.t.length - 1] - buf.t[0] : 0",
        )
        .await;
        (span.as_f64().unwrap() > 5.0).then_some(())
    })
    .await;
    // The page counts the snapshots it receives each second (the server sends 30 Hz).
    let rate = until("a second of stream", || async {
        let hz = js(&c, "return streamHz").await.as_f64().unwrap();
        (hz > 0.0).then_some(hz)
    })
    .await;
    assert!(rate > 15.0, "snapshots seen at {rate:.1} Hz");
    let png = c.screenshot().await.unwrap();
    let shot = out_dir().join("dashboard.png");
    std::fs::write(&shot, &png).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "a PNG");

    // A fall (pressed down hard through the API): the banner says so; its Reset button
    // starts a new run and the banner goes.
    let hidden = "return document.getElementById('fallen').hidden";
    assert_eq!(js(&c, hidden).await, true, "no banner while walking");
    let push = json!({"body": "pelvis", "force": [0.0, -50.0], "duration_s": 1.0});
    let (s, v) = server.call("POST", "/api/perturb", Some(&push.to_string()));
    assert_eq!(s, 200, "{v}");
    // One script call: read apart, the text could come from before the banner showed
    // (innerText of a hidden element is its bare textContent, without the reason).
    let banner = until("the fall banner", || async {
        let v = js(
            &c,
            "const e = document.getElementById('fallen'); return e.hidden ? null : e.innerText",
        )
        .await;
        v.as_str().map(str::to_string)
    })
    .await;
    // (Which limit it crosses first depends on the phase the push meets, in wall time;
    // pressed down, the model may also crouch and stop stepping: a stall.)
    assert!(
        (banner.contains("The model has fallen")
            && ["hip_too_low", "pitch"].iter().any(|r| banner.contains(r)))
            || (banner.contains("The model has stopped stepping") && banner.contains("stalled")),
        "{banner}"
    );
    std::fs::write(
        out_dir().join("dashboard-fallen.png"),
        c.screenshot().await.unwrap(),
    )
    .unwrap();
    click(&c, Locator::Id("fallen-reset")).await;
    until("the banner to go", || async {
        (js(&c, hidden).await == true).then_some(())
    })
    .await;
    let s = server.get("/api/state");
    assert_eq!(s["fallen"], false, "{s}");
    assert!(s["t"].as_f64().unwrap() < 5.0, "a new run: {s}");

    // Restart the server on the same port: the page reconnects by itself, no reload.
    drop(server);
    until("the page to notice", || async {
        text(&c, "#conn")
            .await
            .starts_with("disconnected")
            .then_some(())
    })
    .await;
    server = serve(port, &rec_dir);
    until("the page to reconnect", || async {
        (text(&c, "#conn").await == "connected").then_some(())
    })
    .await;
    // A fresh run: simulated time started again, and the page follows it.
    until("the page to show the new run", || async {
        let t = js(&c, "return latest.t").await.as_f64().unwrap();
        let now = server.get("/api/state")["t"].as_f64().unwrap();
        (t <= now && now < 5.0).then_some(())
    })
    .await;

    c.close().await.unwrap();
    drop(server);
    eprintln!(
        "dashboard test: {:.1} s; page {page_bytes} bytes; stream seen at {rate:.1} Hz; screenshot {}",
        started.elapsed().as_secs_f64(),
        shot.display()
    );
    let _ = std::fs::remove_dir_all(&scratch);
}
