//! Headless Chromium (Debian's `chromium` and `chromium-driver`, installed by .ci/run),
//! driven over WebDriver: the dashboard test and the Rerun viewer test.
use super::{free_port, Proc};
use fantoccini::{Client, ClientBuilder};
use serde_json::json;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// Poll `f` until it returns Some, or fail naming `what` after `timeout`.
pub async fn until<T, F: std::future::Future<Output = Option<T>>>(
    what: &str,
    timeout: Duration,
    mut f: impl FnMut() -> F,
) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// chromedriver on a free port, and a WebDriver session in a fresh headless Chromium with
/// these arguments besides the ones every test needs (profile folder, no sandbox: CI runs
/// as root; no network beyond loopback).
pub async fn browser(profile: &Path, args: &[&str]) -> (Proc, Client) {
    for bin in [CHROMIUM, CHROMEDRIVER] {
        assert!(
            Path::new(bin).exists(),
            "{bin} is missing: the browser tests need Debian's chromium and chromium-driver \
             (apt-get install chromium chromium-driver; .ci/run installs them)"
        );
    }
    let port = free_port();
    let driver = Proc::spawn(
        Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    )
    .expect("start chromedriver");
    let url = format!("http://127.0.0.1:{port}");
    until(
        "chromedriver to listen",
        Duration::from_secs(20),
        || async { ureq::get(&format!("{url}/status")).call().ok().map(|_| ()) },
    )
    .await;
    let mut all = vec![
        "--no-sandbox".to_string(),
        "--disable-quic".into(),
        "--no-first-run".into(),
        "--disable-background-networking".into(),
        "--disable-component-update".into(),
        "--disable-sync".into(),
        format!("--user-data-dir={}", profile.display()),
    ];
    all.extend(args.iter().map(|a| a.to_string()));
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({ "binary": CHROMIUM, "args": all }),
    );
    let client = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&url)
        .await
        .expect("a WebDriver session in headless Chromium");
    (driver, client)
}
