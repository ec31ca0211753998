//! The scheduler as a library, the mini-redis way: real workers served in this process on
//! `127.0.0.1:0` with `grasp_worker::run`, driven by `Scheduler::plan`, stopped through their
//! shutdown futures.

use std::time::Duration;

use grasp_coordinator::scheduler::{ClusterConfig, JobShape, Reduction, Scheduler, WorkerSource};
use grasp_core::part::Part;
use grasp_core::plan::{PlanConfig, PlanOutputs, plan};
use grasp_worker::WorkerConfig;

fn part() -> Part {
    Part::from_json_str(r#"{"name":"l","vertices":[[0,0],[80,0],[80,10],[10,10],[10,60],[0,60]]}"#)
        .expect("valid")
}

/// A worker on a free loopback port; it stops when the returned sender is dropped or fired.
async fn worker() -> (String, tokio::sync::oneshot::Sender<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("binds");
    let address = listener.local_addr().expect("address").to_string();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let config = WorkerConfig {
        threads: 1,
        ..WorkerConfig::default()
    };
    tokio::spawn(grasp_worker::run(listener, config, async {
        let _ = stopped.await;
    }));
    (address, stop)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scheduler_over_in_process_workers_folds_the_in_process_result() {
    let part = part();
    let config = PlanConfig {
        schedule: vec![30, 90],
        elimination: 0.5,
        ..PlanConfig::default()
    };
    let outputs = PlanOutputs { matrix: true };
    let expected = plan(&part, &config, outputs, &|_| {}).expect("plans");
    let (a, stop_a) = worker().await;
    let (b, stop_b) = worker().await;
    let scheduler = Scheduler::new(ClusterConfig {
        workers: WorkerSource::List(vec![a.clone(), b.clone()]),
        resolve_patience: Duration::from_secs(10),
        ..ClusterConfig::default()
    });
    for (shard_size, reduction) in [
        (1, Reduction::Sync),
        (7, Reduction::Backup),
        (50, Reduction::Sync),
    ] {
        let shape = JobShape {
            reduction,
            shard_size,
        };
        let outcome = tokio::time::timeout(
            Duration::from_secs(120),
            scheduler.plan(&part, &config, outputs, shape, &|_| {}),
        )
        .await
        .expect("in time")
        .expect("finishes");
        assert_eq!(
            outcome.result, expected,
            "shards of {shard_size}, {reduction:?}"
        );
        let answered: u64 = outcome.workers.iter().map(|w| w.shards).sum();
        assert!(answered >= 120 / shard_size, "{:?}", outcome.workers);
    }
    // With one worker stopped the other finishes the job alone.
    let _ = stop_a.send(());
    let outcome = scheduler
        .plan(
            &part,
            &config,
            outputs,
            JobShape {
                reduction: Reduction::Sync,
                shard_size: 10,
            },
            &|_| {},
        )
        .await
        .expect("finishes on the other worker");
    assert_eq!(outcome.result, expected);
    drop(stop_b);
}
