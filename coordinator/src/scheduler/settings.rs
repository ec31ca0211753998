//! [`ClusterSettings`]: how a run reaches its workers, every setting optional, and its one
//! `resolve` into a [`ClusterConfig`]: the one place for the cluster settings' defaults and
//! checks, used by the command line's flags and by the Python package's keywords alike.

use std::path::{Path, PathBuf};
use std::time::Duration;

use grasp_proto::limits::{
    DEFAULT_SHARD_ATTEMPTS, MAX_SHARD_ATTEMPTS, MAX_SHARD_ROWS, check_shard_size,
};
use grasp_proto::serve::ClientTls;

use super::{ClusterConfig, WorkerSource};

/// Seconds a round waits for its first healthy worker, and a shard for its answer, by default.
pub const DEFAULT_RESOLVE_TIMEOUT_SECS: f64 = 60.0;
pub const DEFAULT_SHARD_DEADLINE_SECS: f64 = 60.0;
/// Calls in flight to one worker, over all jobs, by default.
pub const DEFAULT_WORKER_SLOTS: usize = 4;
/// Largest gRPC message to or from workers (and a coordinator's clients), by default.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// How a run reaches its workers, under the command line's flag names: `None` is the default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClusterSettings {
    /// Fixed worker addresses (`host:port`).
    pub workers: Option<Vec<String>>,
    /// Every address a name resolves to (`name:port`), looked up again while a job runs.
    pub workers_dns: Option<String>,
    /// Seconds a round waits for its first healthy worker.
    pub resolve_timeout: Option<f64>,
    /// Perturbation indices per shard.
    pub shard_size: Option<u64>,
    /// Seconds before an unanswered shard is retried elsewhere.
    pub shard_deadline: Option<f64>,
    /// Attempts per shard before the job fails.
    pub shard_attempts: Option<u32>,
    /// Calls in flight to one worker at once.
    pub worker_slots: Option<usize>,
    /// Largest gRPC message, bytes.
    pub max_message_bytes: Option<usize>,
    /// The bearer token's file (else `GRASP_TOKEN`).
    pub token_file: Option<PathBuf>,
    /// Talk TLS, trusting this CA certificate (PEM).
    pub tls_ca: Option<PathBuf>,
    /// The name the servers' certificates must carry.
    pub tls_domain: Option<String>,
}

/// A cluster setting the run cannot go with, named as the command line's flag.
#[derive(Debug, thiserror::Error)]
pub enum InvalidCluster {
    /// One setting's value is outside what it accepts.
    #[error("invalid {setting} = {value}: {accepts}")]
    OutOfRange {
        /// The flag's name without dashes, as in `shard-size`.
        setting: &'static str,
        value: String,
        /// What it accepts, as in `from 1 to 100 attempts`.
        accepts: String,
    },
    #[error("--workers needs at least one host:port")]
    NoWorkers,
    #[error("--workers-dns {0:?} needs a port: name:port")]
    DnsWithoutPort(String),
    #[error("--workers and --workers-dns exclude each other: name the workers one way")]
    WorkersTwice,
    #[error("--tls-domain needs --tls-ca: the domain is checked against that CA's certificates")]
    DomainWithoutCa,
    #[error(transparent)]
    Token(#[from] grasp_proto::auth::TokenError),
    #[error("cannot read CA certificate {path}: {source}")]
    UnreadableCa {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl InvalidCluster {
    fn out_of_range(
        setting: &'static str,
        value: impl std::fmt::Display,
        accepts: impl Into<String>,
    ) -> InvalidCluster {
        InvalidCluster::OutOfRange {
            setting,
            value: value.to_string(),
            accepts: accepts.into(),
        }
    }
}

/// The least work, in evaluation units (one grasp on one perturbation: 0.15-0.3 us of one
/// core on the example parts), a shard of a chosen size carries: a shard costs the
/// coordinator and its worker about 0.5 ms beyond its work on loopback (docs/perf.md), and
/// twenty times that keeps the overhead under 5%.
pub const CHOSEN_SHARD_UNITS: u64 = 70_000;

/// The fewest shards per worker a round of a chosen shard size keeps, where its rows allow:
/// a straggler's shards can go to the others, and backup copies have shards to copy.
pub const CHOSEN_SHARDS_PER_WORKER: u64 = 4;

/// The shard size the coordinator chooses for a round of `rows` rows, each costing
/// `row_units` evaluation units, over `workers` workers (`WorkerSource::planned_count`),
/// when neither the job nor the operator names one: the smaller of the rows that carry [`CHOSEN_SHARD_UNITS`] of work and
/// the rows that give every worker [`CHOSEN_SHARDS_PER_WORKER`] shards, one row at least.
/// Large rounds get shards large enough to hide their overhead; small ones keep enough shards
/// to spread and to back up.
pub fn chosen_shard_rows(rows: u64, row_units: u64, workers: usize) -> u64 {
    let for_overhead = CHOSEN_SHARD_UNITS.div_ceil(row_units.max(1));
    let workers = u64::try_from(workers.max(1)).unwrap_or(u64::MAX);
    let for_spread = rows / CHOSEN_SHARDS_PER_WORKER.saturating_mul(workers);
    for_overhead.min(for_spread).clamp(1, MAX_SHARD_ROWS)
}

/// `shard-size`, checked: one row at least, and no more than a worker takes.
pub fn check_shard_size_setting(rows: u64) -> Result<u64, InvalidCluster> {
    check_shard_size(rows)
        .map_err(|e| InvalidCluster::out_of_range("shard-size", rows, e.to_string()))
}

/// `seconds` within `(0, most]` (or `[0, most]` when `zero` is allowed), named `setting`.
fn check_seconds(
    setting: &'static str,
    seconds: f64,
    zero: bool,
) -> Result<Duration, InvalidCluster> {
    let low_ok = if zero { seconds >= 0.0 } else { seconds > 0.0 };
    if seconds.is_finite() && low_ok && seconds <= 86_400.0 {
        return Ok(Duration::from_secs_f64(seconds));
    }
    let accepts = if zero {
        "seconds from 0 to 86400"
    } else {
        "seconds, more than 0 and at most 86400"
    };
    Err(InvalidCluster::out_of_range(setting, seconds, accepts))
}

impl ClusterSettings {
    /// The shard size: the setting, checked, or `None` (chosen for each round).
    pub fn shard_size(&self) -> Result<Option<u64>, InvalidCluster> {
        self.shard_size.map(check_shard_size_setting).transpose()
    }

    /// The bearer token from the token file or `GRASP_TOKEN`.
    pub fn token(&self) -> Result<Option<String>, InvalidCluster> {
        Ok(grasp_proto::auth::read_token(self.token_file.as_deref())?)
    }

    /// What clients trust: the CA certificate read, and the domain.
    pub fn tls(&self) -> Result<Option<ClientTls>, InvalidCluster> {
        if self.tls_domain.is_some() && self.tls_ca.is_none() {
            return Err(InvalidCluster::DomainWithoutCa);
        }
        self.tls_ca
            .as_deref()
            .map(|path| read_ca(path, self.tls_domain.as_deref()))
            .transpose()
    }

    /// The cluster configuration, or `None` when no workers are named. Every setting is
    /// checked either way: a bad value is an error even where it would not be used.
    pub fn resolve(&self) -> Result<Option<ClusterConfig>, InvalidCluster> {
        let shard_size = self.shard_size()?;
        let shard_deadline = check_seconds(
            "shard-deadline",
            self.shard_deadline.unwrap_or(DEFAULT_SHARD_DEADLINE_SECS),
            false,
        )?;
        let max_attempts = self.shard_attempts.unwrap_or(DEFAULT_SHARD_ATTEMPTS);
        if !(1..=MAX_SHARD_ATTEMPTS).contains(&max_attempts) {
            return Err(InvalidCluster::out_of_range(
                "shard-attempts",
                max_attempts,
                format!("from 1 to {MAX_SHARD_ATTEMPTS} attempts"),
            ));
        }
        let slots_per_worker = self.worker_slots.unwrap_or(DEFAULT_WORKER_SLOTS);
        if !(1..=1024).contains(&slots_per_worker) {
            return Err(InvalidCluster::out_of_range(
                "worker-slots",
                slots_per_worker,
                "from 1 to 1024 calls per worker",
            ));
        }
        let resolve_patience = check_seconds(
            "resolve-timeout",
            self.resolve_timeout.unwrap_or(DEFAULT_RESOLVE_TIMEOUT_SECS),
            true,
        )?;
        let max_message_bytes = self.max_message_bytes.unwrap_or(DEFAULT_MAX_MESSAGE_BYTES);
        if !(1024..=1 << 31).contains(&max_message_bytes) {
            return Err(InvalidCluster::out_of_range(
                "max-message-bytes",
                max_message_bytes,
                "from 1024 to 2147483648",
            ));
        }
        let tls = self.tls()?;
        let Some(workers) = self.source()? else {
            return Ok(None);
        };
        Ok(Some(ClusterConfig {
            workers,
            resolve_patience,
            shard_size,
            shard_deadline,
            max_attempts,
            slots_per_worker,
            max_message_bytes,
            token: self.token()?,
            tls,
            ..ClusterConfig::default()
        }))
    }

    /// Where the workers are, if anywhere.
    fn source(&self) -> Result<Option<WorkerSource>, InvalidCluster> {
        match (&self.workers, &self.workers_dns) {
            (Some(_), Some(_)) => Err(InvalidCluster::WorkersTwice),
            (Some(list), None) => {
                if list.is_empty() || list.iter().any(|w| w.trim().is_empty()) {
                    return Err(InvalidCluster::NoWorkers);
                }
                let list = list.iter().map(|w| w.trim().to_owned()).collect();
                Ok(Some(WorkerSource::List(list)))
            }
            (None, Some(name)) if !name.contains(':') => {
                Err(InvalidCluster::DnsWithoutPort(name.clone()))
            }
            (None, Some(name)) => Ok(Some(WorkerSource::Dns(name.clone()))),
            (None, None) => Ok(None),
        }
    }
}

/// The client TLS settings from a CA file and an optional server name.
pub fn read_ca(path: &Path, domain: Option<&str>) -> Result<ClientTls, InvalidCluster> {
    let ca_pem = std::fs::read(path).map_err(|source| InvalidCluster::UnreadableCa {
        path: path.to_owned(),
        source,
    })?;
    Ok(ClientTls {
        ca_pem,
        domain: domain.map(str::to_owned),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listed() -> ClusterSettings {
        ClusterSettings {
            workers: Some(vec![" 127.0.0.1:1 ".to_owned()]),
            ..ClusterSettings::default()
        }
    }

    #[test]
    fn a_chosen_shard_hides_its_overhead_and_leaves_shards_to_spread() {
        // A large round: shards of 70,000 units (flange plate: 160 grasps + a 20-vertex draw).
        assert_eq!(chosen_shard_rows(40_000, 170, 4), 412);
        assert_eq!(CHOSEN_SHARD_UNITS.div_ceil(170), 412);
        // The same round over 100 workers: 4 shards each come first.
        assert_eq!(chosen_shard_rows(40_000, 170, 100), 100);
        // A small round or a dear row: never below one row.
        assert_eq!(chosen_shard_rows(10, 170, 4), 1);
        assert_eq!(chosen_shard_rows(0, 170, 4), 1);
        assert_eq!(chosen_shard_rows(1_000_000, 5_000 * 100, 2), 1);
        // Rows of one unit, many of them: 70,000 rows (and no division by zero workers).
        assert_eq!(chosen_shard_rows(u64::MAX, 1, 1), CHOSEN_SHARD_UNITS);
        assert_eq!(chosen_shard_rows(u64::MAX, 0, 0), CHOSEN_SHARD_UNITS);
        // Never more rows than a round's share, never fewer for more work per row.
        for rows in [1, 100, 4_000, 1_000_000] {
            for units in [1, 170, 5_000] {
                for workers in [1, 2, 10, 500] {
                    let size = chosen_shard_rows(rows, units, workers);
                    assert!(size >= 1);
                    assert!(size <= (rows / (4 * workers as u64)).max(1));
                    assert!(size >= chosen_shard_rows(rows, units * 2, workers));
                }
            }
        }
    }

    #[test]
    fn defaults_are_the_schedulers() {
        let config = listed().resolve().unwrap().unwrap();
        let default = ClusterConfig::default();
        assert_eq!(config.shard_size, default.shard_size);
        assert_eq!(config.max_attempts, default.max_attempts);
        assert_eq!(config.slots_per_worker, default.slots_per_worker);
        assert_eq!(config.max_message_bytes, default.max_message_bytes);
        assert_eq!(config.shard_deadline, default.shard_deadline);
        assert_eq!(config.resolve_patience, default.resolve_patience);
        assert!(matches!(config.workers, WorkerSource::List(l) if l == ["127.0.0.1:1"]));
        assert!(ClusterSettings::default().resolve().unwrap().is_none());
    }

    #[test]
    fn every_setting_is_checked_even_without_workers() {
        let cases: [(ClusterSettings, &str); 8] = [
            (
                ClusterSettings {
                    shard_size: Some(0),
                    ..Default::default()
                },
                "invalid shard-size = 0",
            ),
            (
                ClusterSettings {
                    shard_deadline: Some(0.0),
                    ..Default::default()
                },
                "shard-deadline",
            ),
            (
                ClusterSettings {
                    shard_attempts: Some(101),
                    ..Default::default()
                },
                "shard-attempts",
            ),
            (
                ClusterSettings {
                    worker_slots: Some(0),
                    ..Default::default()
                },
                "worker-slots",
            ),
            (
                ClusterSettings {
                    resolve_timeout: Some(-1.0),
                    ..Default::default()
                },
                "resolve-timeout",
            ),
            (
                ClusterSettings {
                    max_message_bytes: Some(10),
                    ..Default::default()
                },
                "max-message-bytes",
            ),
            (
                ClusterSettings {
                    tls_domain: Some("x".into()),
                    ..Default::default()
                },
                "--tls-ca",
            ),
            (
                ClusterSettings {
                    tls_ca: Some("/nonexistent/ca.pem".into()),
                    ..Default::default()
                },
                "cannot read CA",
            ),
        ];
        for (settings, message) in cases {
            let error = settings.resolve().unwrap_err().to_string();
            assert!(error.contains(message), "{error:?} should name {message:?}");
        }
    }

    #[test]
    fn workers_are_named_one_way_with_something_in_them() {
        let both = ClusterSettings {
            workers_dns: Some("w:1".into()),
            ..listed()
        };
        assert!(matches!(both.resolve(), Err(InvalidCluster::WorkersTwice)));
        let empty = ClusterSettings {
            workers: Some(vec![" ".into()]),
            ..Default::default()
        };
        assert!(matches!(empty.resolve(), Err(InvalidCluster::NoWorkers)));
        let portless = ClusterSettings {
            workers_dns: Some("workers".into()),
            ..Default::default()
        };
        assert!(matches!(
            portless.resolve(),
            Err(InvalidCluster::DnsWithoutPort(_))
        ));
    }
}
