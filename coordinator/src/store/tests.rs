use super::*;

fn job(id: &str, cache_key: &str) -> NewJob {
    NewJob {
        id: id.to_owned(),
        kind: JobKind::Plan,
        spec: vec![1, 2, 3],
        matrix_in_result: false,
        cache_key: cache_key.to_owned(),
        part_hash: "abcdef0123".to_owned(),
        part_name: "l-bracket".to_owned(),
        request: Some((format!("request-{id}"), vec![9, 9])),
        total: 100,
        submitted_ms: now_ms(),
    }
}

fn shard(round: u32, first: u64, end: u64) -> StoredShard {
    StoredShard {
        round,
        first,
        end,
        answer: vec![round as u8, first as u8, end as u8],
    }
}

fn done() -> Ending {
    Ending::Done {
        result: b"result".to_vec(),
        matrix: None,
    }
}

#[test]
fn a_job_its_shards_and_its_end_survive_reopening() {
    let dir = tempfile::tempdir().unwrap();
    let location = StoreLocation::File(dir.path().join("nested").join("jobs.sqlite"));
    {
        let store = Store::open(&location).unwrap();
        store.insert_job(&job("job-a", "key-a")).unwrap();
        store.record_shard("job-a", &shard(0, 0, 10)).unwrap();
        store.record_shard("job-a", &shard(1, 0, 5)).unwrap();
        // A second copy of a recorded shard keeps the first.
        let mut again = shard(0, 0, 10);
        again.answer = vec![7];
        store.record_shard("job-a", &again).unwrap();
    }
    let store = Store::open(&location).unwrap();
    let unfinished = store.unfinished().unwrap();
    assert_eq!(unfinished.len(), 1);
    let record = &unfinished[0];
    assert_eq!(record.summary.id, "job-a");
    assert_eq!(record.summary.state, StoredState::Running);
    assert_eq!(store.recorded_rows("job-a").unwrap(), 15);
    assert_eq!(
        record.summary.evaluated, 15,
        "a running job's progress: its shards"
    );
    assert_eq!(record.spec, vec![1, 2, 3]);
    assert_eq!(
        record.request,
        Some(("request-job-a".to_owned(), vec![9, 9]))
    );
    assert_eq!(
        store.shards("job-a").unwrap(),
        vec![shard(0, 0, 10), shard(1, 0, 5)]
    );
    store.finish("job-a", &done(), 100).unwrap();
    assert!(store.unfinished().unwrap().is_empty());
    assert_eq!(store.shard_count("job-a").unwrap(), 0);
    let finished = store.cached("key-a").unwrap().unwrap();
    assert_eq!(finished.result.as_deref(), Some(&b"result"[..]));
    assert_eq!(finished.summary.state, StoredState::Done);
    assert!(finished.summary.ended_ms.is_some());
    assert!(store.cached("key-b").unwrap().is_none());
    assert_eq!(
        store
            .by_request_id("request-job-a")
            .unwrap()
            .unwrap()
            .summary
            .id,
        "job-a"
    );
}

#[test]
fn a_second_coordinator_on_one_store_is_refused_until_the_first_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    let location = StoreLocation::File(dir.path().join("jobs.sqlite"));
    let first = Store::open(&location).unwrap();
    let error = Store::open(&location).unwrap_err();
    assert!(matches!(error, StoreError::Locked { .. }), "{error}");
    assert!(error.to_string().contains("in use by another coordinator"));
    // A reader beside it is fine.
    let path = dir.path().join("jobs.sqlite");
    first.insert_job(&job("job-a", "k")).unwrap();
    let reader = Store::open_existing(&path).unwrap();
    assert_eq!(reader.list(&JobFilter::default()).unwrap().len(), 1);
    drop(first);
    Store::open(&location).unwrap();
}

#[test]
fn foreign_damaged_and_newer_files_are_refused_and_left_as_they_were() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "not a database at all, just some words ".repeat(200)).unwrap();
    let error = Store::open(&StoreLocation::File(text.clone())).unwrap_err();
    assert!(matches!(error, StoreError::Foreign { .. }), "{error}");
    assert!(
        std::fs::read_to_string(&text)
            .unwrap()
            .starts_with("not a database")
    );

    let other = dir.path().join("other.sqlite");
    Connection::open(&other)
        .unwrap()
        .execute_batch("CREATE TABLE things (x INTEGER); INSERT INTO things VALUES (1);")
        .unwrap();
    let error = Store::open(&StoreLocation::File(other.clone())).unwrap_err();
    assert!(error.to_string().contains("another program"), "{error}");

    let newer = dir.path().join("newer.sqlite");
    drop(Store::open(&StoreLocation::File(newer.clone())).unwrap());
    Connection::open(&newer)
        .unwrap()
        .execute_batch(&format!("PRAGMA user_version = {};", SCHEMA_VERSION + 1))
        .unwrap();
    let error = Store::open(&StoreLocation::File(newer.clone())).unwrap_err();
    assert!(matches!(error, StoreError::Newer { found, .. } if found == SCHEMA_VERSION + 1));
    assert!(error.to_string().contains("newer than this grasp's"));

    // A store whose pages were overwritten past its header.
    let damaged = dir.path().join("damaged.sqlite");
    {
        let store = Store::open(&StoreLocation::File(damaged.clone())).unwrap();
        for i in 0..200 {
            store.insert_job(&job(&format!("job-{i}"), "k")).unwrap();
        }
    }
    let mut bytes = std::fs::read(&damaged).unwrap();
    for byte in bytes.iter_mut().skip(4096) {
        *byte = 0x5a;
    }
    std::fs::write(&damaged, &bytes).unwrap();
    let error = Store::open(&StoreLocation::File(damaged)).unwrap_err();
    assert!(matches!(error, StoreError::Foreign { .. }), "{error}");

    let error = Store::open_existing(&dir.path().join("absent.sqlite")).unwrap_err();
    assert!(matches!(error, StoreError::Missing(_)), "{error}");
}

#[test]
fn a_full_store_fails_the_write_and_records_nothing_of_it() {
    let store = Store::open(&StoreLocation::Memory).unwrap();
    store.insert_job(&job("job-a", "k")).unwrap();
    store.record_shard("job-a", &shard(0, 0, 10)).unwrap();
    store.limit_size(64 * 1024).unwrap();
    let big = StoredShard {
        answer: vec![0xab; 1 << 20],
        ..shard(0, 10, 20)
    };
    let error = store.record_shard("job-a", &big).unwrap_err();
    assert!(matches!(error, StoreError::Write(_)), "{error}");
    assert!(error.to_string().contains("full"), "{error}");
    let ending = Ending::Done {
        result: vec![0xcd; 1 << 20],
        matrix: None,
    };
    assert!(matches!(
        store.finish("job-a", &ending, 20),
        Err(StoreError::Write(_))
    ));
    // Neither the shard nor the ending: the job is as it was, and resumable.
    assert_eq!(store.shards("job-a").unwrap(), vec![shard(0, 0, 10)]);
    let record = store.job("job-a").unwrap().unwrap();
    assert_eq!(record.summary.state, StoredState::Running);
    assert_eq!(store.recorded_rows("job-a").unwrap(), 10);
    assert!(record.result.is_none());
}

#[test]
fn listing_filters_by_state_part_and_date_newest_first() {
    let store = Store::open(&StoreLocation::Memory).unwrap();
    for (i, hash) in ["aa11", "aa22", "bb33"].iter().enumerate() {
        let mut new = job(&format!("job-{i}"), "k");
        new.part_hash = (*hash).to_owned();
        new.submitted_ms = 1_000 * (i as i64 + 1);
        new.request = None;
        store.insert_job(&new).unwrap();
    }
    store.finish("job-1", &done(), 100).unwrap();
    let ids = |filter: JobFilter| -> Vec<String> {
        store
            .list(&filter)
            .unwrap()
            .into_iter()
            .map(|s| s.id)
            .collect()
    };
    assert_eq!(ids(JobFilter::default()), ["job-2", "job-1", "job-0"]);
    let done_only = JobFilter {
        state: Some(StoredState::Done),
        ..JobFilter::default()
    };
    assert_eq!(ids(done_only), ["job-1"]);
    let by_part = JobFilter {
        part_hash: Some("AA".to_owned()),
        ..JobFilter::default()
    };
    assert_eq!(ids(by_part), ["job-1", "job-0"]);
    let wildcard = JobFilter {
        part_hash: Some("%".to_owned()),
        ..JobFilter::default()
    };
    assert!(ids(wildcard).is_empty());
    let window = JobFilter {
        since_ms: Some(2_000),
        until_ms: Some(3_000),
        ..JobFilter::default()
    };
    assert_eq!(ids(window), ["job-1"]);
    let one = JobFilter {
        limit: Some(1),
        ..JobFilter::default()
    };
    assert_eq!(ids(one), ["job-2"]);
}

#[test]
fn only_ended_jobs_are_deleted_and_collected() {
    let store = Store::open(&StoreLocation::Memory).unwrap();
    store.insert_job(&job("job-a", "k")).unwrap();
    store.insert_job(&job("job-b", "k")).unwrap();
    store.record_shard("job-a", &shard(0, 0, 10)).unwrap();
    assert!(matches!(
        store.delete("job-a"),
        Err(StoreError::Unfinished(_))
    ));
    assert!(matches!(
        store.delete("job-zz"),
        Err(StoreError::NotFound(_))
    ));
    store.finish("job-b", &done(), 100).unwrap();
    assert_eq!(store.gc(now_ms() + 1).unwrap(), 1);
    assert!(store.job("job-b").unwrap().is_none());
    assert_eq!(store.gc(now_ms() + 1).unwrap(), 0);
    store
        .finish(
            "job-a",
            &Ending::Cancelled {
                error: b"cancelled".to_vec(),
            },
            10,
        )
        .unwrap();
    store.delete("job-a").unwrap();
    assert!(store.list(&JobFilter::default()).unwrap().is_empty());
}
