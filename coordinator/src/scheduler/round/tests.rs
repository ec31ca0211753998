//! The round state machine without a network: retries, back-pressure, backups, async
//! rounds, windows and the messages that name what is missing.

use super::*;
use grasp_core::plan::ShardResult;

/// The rounds of these tests carry plan shards; the machine is the same for any answer.
type Round = RoundState<ShardResult>;

fn result(first: u64, end: u64) -> ShardResult {
    let mut shard = ShardResult::empty(first, 1);
    shard.end = end;
    shard
}

fn config(reduction: Reduction) -> RoundConfig {
    RoundConfig {
        shard_size: 10,
        reduction,
        max_attempts: 2,
        window: 4,
    }
}

fn work(take: Take) -> Assignment {
    match take {
        Take::Work(a) => a,
        other => panic!("expected work, got {other:?}"),
    }
}

fn answer(round: &mut Round, a: &Assignment) -> Vec<(u64, u64)> {
    match round.complete(a.ticket, result(a.first, a.end), Duration::ZERO) {
        Completion::Accepted(ready) => ready
            .iter()
            .map(|f| (f.result.first, f.result.end))
            .collect(),
        Completion::Late => panic!("late"),
    }
}

fn busy() -> ShardFailure {
    ShardFailure::Status {
        code: tonic::Code::ResourceExhausted,
        message: "busy".into(),
    }
}

#[test]
fn shards_cover_the_round_and_fold_in_index_order() {
    let now = Instant::now();
    let mut round = Round::new(100, 135, config(Reduction::Sync));
    let w = round.join();
    let a = work(round.take(w, now));
    let b = work(round.take(w, now));
    let c = work(round.take(w, now));
    let d = work(round.take(w, now));
    assert_eq!(
        [
            (a.first, a.end),
            (b.first, b.end),
            (c.first, c.end),
            (d.first, d.end)
        ],
        [(100, 110), (110, 120), (120, 130), (130, 135)]
    );
    assert!(matches!(round.take(w, now), Take::Wait));
    // Out of order: nothing folds until the prefix is complete.
    assert_eq!(answer(&mut round, &c), vec![]);
    assert_eq!(answer(&mut round, &b), vec![]);
    assert_eq!(
        answer(&mut round, &a),
        vec![(100, 110), (110, 120), (120, 130)]
    );
    assert!(!round.finished());
    assert_eq!(answer(&mut round, &d), vec![(130, 135)]);
    assert!(round.finished() && round.over());
    assert!(matches!(round.take(w, now), Take::Exit));
    assert_eq!(round.rows_completed(), 35);
    assert_eq!(round.held(), 0);
}

#[test]
fn the_window_bounds_what_a_straggler_holds_back() {
    let now = Instant::now();
    let mut round = Round::new(0, 1_000_000, config(Reduction::Sync));
    let slow = round.join();
    let fast = round.join();
    let straggler = work(round.take(slow, now));
    // The fast worker gets at most window - 1 more, then waits.
    for _ in 0..3 {
        let a = work(round.take(fast, now));
        assert_eq!(answer(&mut round, &a), vec![]);
    }
    assert!(matches!(round.take(fast, now), Take::Wait));
    assert!(round.held() <= 4);
    assert_eq!(answer(&mut round, &straggler).len(), 4);
    assert!(matches!(round.take(fast, now), Take::Work(_)));
}

#[test]
fn a_failed_shard_is_retried_elsewhere_and_fails_the_round_when_out_of_attempts() {
    let now = Instant::now();
    let mut round = Round::new(0, 10, config(Reduction::Sync));
    let w0 = round.join();
    let w1 = round.join();
    let a = work(round.take(w0, now));
    round.fail(a.ticket, "w0", ShardFailure::Deadline);
    // Not back to the worker that just failed it while another is live.
    assert!(matches!(round.take(w0, now), Take::Wait));
    let again = work(round.take(w1, now));
    assert_eq!((again.first, again.end), (0, 10));
    round.fail(
        again.ticket,
        "w1",
        ShardFailure::Malformed("garbage".into()),
    );
    assert!(round.over() && !round.finished());
    let error = round.error().expect("failed");
    assert!(
        error.contains("worker w1") && error.contains("garbage"),
        "{error}"
    );
    assert_eq!(round.failure_of(0).map(|f| f.worker.as_str()), Some("w1"));
    assert_eq!(round.missing().to_string(), "[0, 10)");
    assert!(matches!(round.take(w0, now), Take::Exit));
}

#[test]
fn the_only_worker_may_retry_its_own_failure() {
    let now = Instant::now();
    let mut round = Round::new(0, 10, config(Reduction::Sync));
    let w = round.join();
    let other = round.join();
    round.worker_down(other);
    let a = work(round.take(w, now));
    round.fail(a.ticket, "w", ShardFailure::Deadline);
    assert!(matches!(round.take(w, now), Take::Work(_)));
}

#[test]
fn back_pressure_uses_no_attempt() {
    let now = Instant::now();
    let mut round = Round::new(0, 10, config(Reduction::Sync));
    let w = round.join();
    for _ in 0..50 {
        let a = work(round.take(w, now));
        round.fail(a.ticket, "w", busy());
        assert!(!round.over());
    }
    let a = work(round.take(w, now));
    assert_eq!(answer(&mut round, &a), vec![(0, 10)]);
    assert!(round.finished());
}

#[test]
fn a_lying_worker_is_a_counted_failure() {
    let now = Instant::now();
    let mut round = Round::new(0, 20, config(Reduction::Sync));
    let liar = round.join();
    let honest = round.join();
    let a = work(round.take(liar, now));
    round.fail(
        a.ticket,
        "liar",
        ShardFailure::Mismatch("wrong size".into()),
    );
    let b = work(round.take(honest, now));
    assert_eq!((b.first, b.end), (0, 10));
    let c = work(round.take(honest, now));
    assert_eq!(answer(&mut round, &b), vec![(0, 10)]);
    assert_eq!(answer(&mut round, &c), vec![(10, 20)]);
    assert!(round.finished());
}

#[test]
fn backup_copies_go_to_idle_proven_workers_and_the_first_answer_wins() {
    let now = Instant::now();
    let mut round = Round::new(0, 20, config(Reduction::Backup));
    let slow = round.join();
    let fast = round.join();
    let straggler = work(round.take(slow, now));
    // Not proven yet: no backup copy.
    let b = work(round.take(fast, now));
    assert!(matches!(round.take(fast, now), Take::Wait));
    assert_eq!(answer(&mut round, &b), vec![]);
    let copy = work(round.take(fast, now));
    assert_eq!((copy.first, copy.end), (0, 10));
    assert_eq!(round.backups(), 1);
    // No third copy.
    assert!(matches!(round.take(fast, now), Take::Wait));
    assert_eq!(answer(&mut round, &copy), vec![(0, 10), (10, 20)]);
    assert!(straggler.cancel.is_cancelled());
    assert!(matches!(
        round.complete(straggler.ticket, result(0, 10), Duration::ZERO),
        Completion::Late
    ));
    round.forget(straggler.ticket);
    assert!(round.finished());
}

#[test]
fn a_cancelled_copy_requeues_its_shard_when_no_other_copy_runs() {
    let now = Instant::now();
    let mut round = Round::new(0, 10, config(Reduction::Sync));
    let w = round.join();
    let a = work(round.take(w, now));
    round.forget(a.ticket);
    let again = work(round.take(w, now));
    assert_eq!((again.first, again.end), (0, 10));
}

#[test]
fn async_rounds_use_the_first_k_shards_to_finish() {
    let now = Instant::now();
    let mut round = Round::new(0, 40, config(Reduction::Async { shards: 2 }));
    let w = round.join();
    let a = work(round.take(w, now));
    let b = work(round.take(w, now));
    let c = work(round.take(w, now));
    assert_eq!(answer(&mut round, &c), vec![(20, 30)]);
    assert_eq!(answer(&mut round, &a), vec![(0, 10)]);
    assert!(round.finished());
    assert!(b.cancel.is_cancelled());
    assert_eq!(round.used(), &[(20, 30), (0, 10)]);
    assert!(matches!(round.take(w, now), Take::Exit));
}

#[test]
fn async_rounds_fail_only_when_too_few_shards_can_finish() {
    let now = Instant::now();
    let mut round = Round::new(0, 30, config(Reduction::Async { shards: 2 }));
    let w = round.join();
    let a = work(round.take(w, now));
    round.fail(a.ticket, "w", ShardFailure::Deadline);
    let a = work(round.take(w, now));
    round.fail(a.ticket, "w", ShardFailure::Deadline);
    assert!(!round.over(), "two shards can still finish");
    let b = work(round.take(w, now));
    round.fail(b.ticket, "w", ShardFailure::Deadline);
    let b = work(round.take(w, now));
    round.fail(b.ticket, "w", ShardFailure::Deadline);
    assert!(round.over() && round.error().is_some());
}

#[test]
fn every_shard_failed_names_the_missing_ranges() {
    let now = Instant::now();
    let mut round = Round::new(0, 1000, config(Reduction::Sync));
    let w = round.join();
    round.abandon("every worker is gone".into());
    assert_eq!(round.error().as_deref(), Some("every worker is gone"));
    assert_eq!(
        round.missing().to_string(),
        "[0, 10), [10, 20), [20, 30), [30, 40), [40, 50), [50, 60) and 94 more"
    );
    let missing = round.missing();
    assert_eq!((missing.listed.len(), missing.unlisted), (100, 0));
    assert_eq!(missing.listed[99], (990, 1000));
    assert!(matches!(round.take(w, now), Take::Exit));
}

#[test]
fn a_synchronous_straggler_is_copied_to_an_idle_worker_and_the_first_answer_wins() {
    let start = Instant::now();
    let mut round = Round::new(0, 20, config(Reduction::Sync));
    let (fast, slow) = (round.join(), round.join());
    let a = work(round.take(fast, start));
    let b = work(round.take(slow, start));
    // The fast worker answers in 10 ms; the slow one's shard is still out.
    assert!(matches!(
        round.complete(a.ticket, result(a.first, a.end), Duration::from_millis(10)),
        Completion::Accepted(ready) if ready.len() == 1
    ));
    // Before the floor, a running shard is no straggler: nothing to do.
    assert!(matches!(
        round.take(fast, start + STRAGGLER_FLOOR / 2),
        Take::Wait
    ));
    // Past it (four times the 10 ms median is less), a copy goes to the idle worker.
    let copy = work(round.take(fast, start + STRAGGLER_FLOOR + Duration::from_millis(1)));
    assert_eq!((copy.first, copy.end), (b.first, b.end));
    assert_eq!(round.backups(), 1);
    // Only one copy per straggler.
    assert!(matches!(
        round.take(fast, start + STRAGGLER_FLOOR * 2),
        Take::Wait
    ));
    assert_eq!(answer(&mut round, &copy), vec![(10, 20)]);
    assert!(b.cancel.is_cancelled(), "the straggling copy is called off");
    assert!(round.finished());
    // An asynchronous round copies nothing.
    let mut round = Round::new(0, 20, config(Reduction::Async { shards: 2 }));
    let (fast, slow) = (round.join(), round.join());
    let a = work(round.take(fast, start));
    let _b = work(round.take(slow, start));
    answer(&mut round, &a);
    assert!(matches!(
        round.take(fast, start + STRAGGLER_FLOOR * 10),
        Take::Wait
    ));
}
