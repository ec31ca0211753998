//! The job page in a real browser: headless Chromium loads it while a job runs on real
//! workers; the page's progress advances without a reload, and once the job is done the page
//! shows its whisker diagram, its best grasp and the numbers of its result.json. The page's
//! screenshot is saved as `target/job-page.png` (docs/job-page.png is one).
//!
//! Chromium is Debian's `chromium` package, which `.ci/run` installs; where it is missing the
//! test says so and passes, except under CI (`CI=true`), where that is a failure.

use std::time::Duration;

use grasp_tests::browser::{Browser, chromium};
use grasp_tests::{WorkerProcess, example_part, grasp, stderr};
use serde_json::Value;

const TOKEN: &str = "browser-test-token";

#[test]
fn the_job_page_follows_a_running_job_and_shows_its_result() {
    let Some(binary) = chromium() else {
        assert!(
            !std::env::var("CI").is_ok_and(|v| v == "true"),
            "the browser test cannot run under CI: no chromium (apt-get install chromium)"
        );
        eprintln!("skipped: no chromium on this machine (apt-get install chromium)");
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let token = grasp_tests::token_file(dir.path(), TOKEN);
    let workers = [
        WorkerProcess::start(&["--token-file", &token, "--threads", "1"]),
        WorkerProcess::start(&["--token-file", &token, "--threads", "1"]),
    ];
    let addresses = format!("{},{}", workers[0].address, workers[1].address);
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &addresses,
        "--token-file",
        &token,
        "--http-listen",
        "127.0.0.1:0",
    ]);
    let page = coordinator.page.clone().expect("a page");

    // The page first, live before the job exists (Chromium may take seconds to start).
    let mut browser = Browser::open(&binary, &format!("{page}#token={TOKEN}"));
    let loaded = browser.wait_for(
        "document.getElementById('status')?.textContent.includes('updated')",
        Duration::from_secs(60),
    );
    assert!(
        loaded,
        "the page never loaded its overview: {}",
        browser.eval("document.body.innerText")
    );
    // A job of some seconds, in small shards: its progress moves many times.
    let out = dir.path().join("out");
    let job = std::thread::spawn({
        let (address, token, out) = (coordinator.address.clone(), token.clone(), out.clone());
        move || {
            grasp(
                &[
                    "plan",
                    example_part("flange-plate").to_str().expect("utf-8"),
                    "-n",
                    "24000",
                    "--shard-size",
                    "100",
                    "--coordinator",
                    &address,
                    "--token-file",
                    &token,
                    "--matrix",
                    out.join("matrix.bin").to_str().expect("utf-8"),
                    "--quiet",
                    "--out",
                    out.to_str().expect("utf-8"),
                ],
                out.parent().expect("a parent"),
            )
        }
    });

    // Progress as the page shows it, without a reload. The workers are paced so that the
    // test does not depend on the machine's speed (a fast machine ran the whole job between
    // two of the page's polls): both are stopped (SIGSTOP: their calls hang, the
    // coordinator waits well inside its shard deadline), the page must then show exactly the
    // coordinator's count, and they run again for a moment, until the page has shown two
    // partial counts; then the job runs to its end.
    let host = grasp_tests::http::host_of(&page).to_owned();
    let job_now = |host: &str| -> Option<(String, String, u64)> {
        let answer = grasp_tests::http::get(host, "/api/overview", Some(TOKEN));
        let overview: Value = serde_json::from_str(&answer.body).ok()?;
        let job = overview["jobs"].as_array()?.first()?;
        Some((
            job["id"].as_str()?.to_owned(),
            job["state"].as_str()?.to_owned(),
            job["evaluated"].as_u64()?,
        ))
    };
    let started = std::time::Instant::now();
    let job_id = loop {
        match job_now(&host) {
            Some((id, state, _)) if state == "running" => break id,
            _ if started.elapsed() > Duration::from_secs(60) => {
                panic!("the job never ran: {:?}", job_now(&host))
            }
            _ => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    let pace = |signal: &str| workers.iter().for_each(|w| w.signal(signal));
    pace("STOP");
    let evaluated_by_coordinator = |host: &str| -> u64 {
        let answer = grasp_tests::http::get(host, &format!("/api/jobs/{job_id}"), Some(TOKEN));
        let job: Value = serde_json::from_str(&answer.body).expect("the job's JSON");
        job["evaluated"].as_u64().expect("a count")
    };
    let shown_by_page = |browser: &mut Browser| -> (String, u64) {
        let state = browser.eval("document.getElementById('job-state')?.dataset.state");
        let evaluated = browser
            .eval("Number(document.getElementById('job-evaluated')?.dataset.value)")
            .as_u64()
            .unwrap_or(0);
        (state.as_str().unwrap_or_default().to_owned(), evaluated)
    };
    let mut seen: Vec<u64> = Vec::new();
    for _ in 0..40 {
        // The page catches up with the stopped job within a few of its polls.
        let mut caught_up = None;
        for _ in 0..50 {
            let expected = evaluated_by_coordinator(&host);
            let (state, shown) = shown_by_page(&mut browser);
            if state == "running" && shown == expected {
                caught_up = Some(shown);
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let Some(shown) = caught_up else {
            pace("CONT");
            panic!(
                "the page did not show the stopped job's count {}: {:?}",
                evaluated_by_coordinator(&host),
                browser.eval("document.body.innerText")
            );
        };
        if seen.last() != Some(&shown) {
            seen.push(shown);
        }
        if seen.iter().filter(|&&k| 0 < k && k < 24000).count() >= 2 {
            break;
        }
        pace("CONT");
        std::thread::sleep(Duration::from_millis(100));
        pace("STOP");
    }
    pace("CONT");
    for _ in 0..600 {
        let (state, evaluated) = shown_by_page(&mut browser);
        if seen.last() != Some(&evaluated) {
            seen.push(evaluated);
        }
        if state == "done" {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    eprintln!("the page showed {seen:?} in {:?}", started.elapsed());
    let output = job.join().expect("the job thread");
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        seen.windows(2).all(|w| w[0] < w[1]),
        "progress went back: {seen:?}"
    );
    let partial = seen.iter().filter(|&&k| 0 < k && k < 24000).count();
    assert!(
        partial >= 2,
        "the page showed fewer than two partial progress values: {seen:?}"
    );
    assert_eq!(seen.last(), Some(&24000), "{seen:?}");

    // The finished job: its diagram, its best grasp, and its numbers, equal to result.json.
    assert!(
        browser.wait_for(
            "!document.getElementById('job-result').hidden \
             && document.getElementById('whisker').complete \
             && document.getElementById('whisker').naturalWidth > 0",
            Duration::from_secs(30)
        ),
        "the page never showed the whisker diagram"
    );
    let text = std::fs::read_to_string(out.join("result.json")).expect("result.json");
    let result: Value = serde_json::from_str(&text).expect("JSON");
    let shown = |browser: &mut Browser, id: &str| {
        browser.eval(&format!("document.getElementById('{id}').dataset.value"))
    };
    let number = |value: Value| -> f64 {
        value
            .as_str()
            .and_then(|s| s.parse().ok())
            .expect("a number")
    };
    let best = &result["best"];
    assert_eq!(
        number(shown(&mut browser, "best-id")),
        best["id"].as_f64().expect("id")
    );
    assert_eq!(
        number(shown(&mut browser, "best-q")),
        best["q"].as_f64().expect("q")
    );
    assert_eq!(
        number(shown(&mut browser, "best-lower")),
        best["q_lower95"].as_f64().expect("bound")
    );
    assert_eq!(
        number(shown(&mut browser, "q-star")),
        result["q_star"].as_f64().expect("Q*")
    );
    assert_eq!(
        browser.eval("document.getElementById('best-trials').textContent"),
        format!("{} / {}", best["successes"], best["trials"])
    );
    assert_eq!(
        browser.eval("document.getElementById('best-q').textContent"),
        format!("{:.4}", best["q"].as_f64().expect("q"))
    );
    // The best grasp drawn on the part, and the files to download.
    assert_eq!(
        browser.eval("document.querySelectorAll('#best-grasp polygon').length"),
        1
    );
    assert_eq!(
        browser.eval("document.querySelector('#best-grasp text').textContent"),
        format!(
            "grasp {}, Q = {:.3}",
            best["id"],
            best["q"].as_f64().expect("q")
        )
    );
    let downloaded =
        browser.eval("fetch(document.getElementById('download-result').href).then(r => r.text())");
    assert_eq!(downloaded.as_str(), Some(text.as_str()));
    assert_eq!(
        browser.eval("document.getElementById('download-matrix').hidden"),
        false,
        "the job kept its matrix: the page offers it"
    );
    // Both workers listed, healthy.
    assert!(browser.wait_for(
        "[...document.querySelectorAll('#workers tbody tr')].filter(r => r.dataset.health === 'healthy').length === 2",
        Duration::from_secs(10)
    ));

    let png = browser.screenshot();
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    let target = grasp_tests::workspace_root().join("target");
    std::fs::create_dir_all(&target).expect("target exists");
    std::fs::write(target.join("job-page.png"), png).expect("the screenshot written");
}
