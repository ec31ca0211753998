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
        let shape = JobShape::new(reduction, Some(shard_size));
        let outcome = tokio::time::timeout(
            Duration::from_secs(120),
            scheduler.plan(&part, &config, outputs, shape, &|_| {}, None),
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
            JobShape::new(Reduction::Sync, Some(10)),
            &|_| {},
            None,
        )
        .await
        .expect("finishes on the other worker");
    assert_eq!(outcome.result, expected);
    drop(stop_b);
}

/// A job resumed with some of its shards already recorded folds exactly the result of an
/// uninterrupted run, and asks the workers only for the shards it lacks: in sync and backup
/// mode, for a one-round plan and for a multi-round elimination.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_resumed_from_its_journal_asks_only_for_the_missing_shards() {
    use std::sync::Arc;

    use grasp_coordinator::scheduler::{ShardJournal, ShardWriter};
    use grasp_coordinator::store::{JobKind, NewJob, Store, StoreLocation, now_ms};

    let part = part();
    let (a, _stop_a) = worker().await;
    let scheduler = Scheduler::new(ClusterConfig {
        workers: WorkerSource::List(vec![a]),
        resolve_patience: Duration::from_secs(10),
        ..ClusterConfig::default()
    });
    let store = Arc::new(Store::open(&StoreLocation::Memory).expect("a store"));
    let writer = ShardWriter::new(store.clone());
    let outputs = PlanOutputs { matrix: true };
    for (job, schedule, reduction) in [
        ("one-round", vec![60], Reduction::Sync),
        ("two-rounds", vec![30, 60], Reduction::Backup),
    ] {
        let config = PlanConfig {
            schedule,
            elimination: 0.5,
            ..PlanConfig::default()
        };
        let expected = plan(&part, &config, outputs, &|_| {}).expect("plans");
        store
            .insert_job(&NewJob {
                id: job.to_owned(),
                kind: JobKind::Plan,
                spec: Vec::new(),
                matrix_in_result: false,
                cache_key: job.to_owned(),
                part_hash: String::new(),
                part_name: String::new(),
                request: None,
                total: config.perturbations(),
                submitted_ms: now_ms(),
            })
            .expect("records the job");
        let shape = JobShape::new(reduction, Some(10));
        let journal = Arc::new(ShardJournal::new(
            writer.clone(),
            job.to_owned(),
            Vec::new(),
        ));
        let first = scheduler
            .plan(&part, &config, outputs, shape, &|_| {}, Some(journal))
            .await
            .expect("finishes");
        assert_eq!(first.result, expected, "{job}");
        let recorded = store.shards(job).expect("reads the shards");
        let shards = config.perturbations() / 10;
        assert_eq!(
            recorded.len() as u64,
            shards,
            "{job}: every shard recorded once"
        );
        // As if killed with every other shard recorded.
        let kept: Vec<_> = recorded.into_iter().step_by(2).collect();
        let replayed = kept.len() as u64;
        let journal = Arc::new(ShardJournal::new(writer.clone(), job.to_owned(), kept));
        let resumed = scheduler
            .plan(
                &part,
                &config,
                outputs,
                shape,
                &|_| {},
                Some(journal.clone()),
            )
            .await
            .expect("finishes");
        assert_eq!(resumed.result, expected, "{job}: the same result");
        let asked: u64 = resumed.workers.iter().map(|w| w.shards).sum();
        assert_eq!(asked, shards - replayed, "{job}: only the missing shards");
        assert_eq!(journal.pending(), 0, "{job}: every recorded shard used");
    }
}
