//! The job store: every job a coordinator admitted, in an embedded SQLite database (through
//! `rusqlite`, compiled in), so that jobs outlive the process.
//!
//! - A job is written when it is admitted, with its whole resolved request (the canonical v2
//!   submit message, in [`NewJob::spec`]), its result-cache key and the client's request id.
//! - Each finished shard's answer is written as it arrives, in its own transaction, before it
//!   counts in the job ([`Store::record_shard`]); a coordinator restarted after `kill -9`
//!   replays them and computes only the rest.
//! - The end (result, or the error) is written in one transaction that also drops the job's
//!   shard answers: a store never holds half an ending.
//!
//! The database runs in WAL mode (readers such as `grasp jobs` never block the coordinator)
//! with `synchronous = NORMAL`: a committed write survives the process being killed; a power
//! cut may lose the last few shards, never the file's consistency. The file carries an
//! application id and a schema version, both checked at open: a foreign file or one written by
//! a newer version is refused, never changed. One coordinator at a time: it holds an exclusive
//! lock on `PATH.lock` (released by the OS however the process ends), and a second one refuses.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OpenFlags, OptionalExtension, params};

mod result;
pub use result::StoredResult;

/// A job's progress: as it ended, or, while it runs, the rows of its recorded shards.
macro_rules! evaluated_column {
    () => {
        "CASE WHEN state = 'running' THEN (SELECT coalesce(sum(end_index - first_index), 0)
             FROM shards WHERE shards.job_id = jobs.id) ELSE evaluated END"
    };
}

/// The schema this coordinator writes; a store with a larger one is refused.
pub const SCHEMA_VERSION: i64 = 1;

/// SQLite's `application_id` of a grasp job store: "GRSP".
const APPLICATION_ID: i64 = 0x4752_5350;

/// How long a write waits for a reader's lock before it fails.
const BUSY_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// The most jobs one listing returns.
pub const MAX_LISTED_JOBS: usize = 100_000;

const SCHEMA: &str = "
CREATE TABLE jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('plan', 'simulation')),
    state TEXT NOT NULL CHECK (state IN ('running', 'done', 'failed', 'cancelled')),
    spec BLOB NOT NULL,
    matrix_in_result INTEGER NOT NULL,
    cache_key TEXT NOT NULL,
    part_hash TEXT NOT NULL,
    part_name TEXT NOT NULL,
    request_id TEXT,
    request BLOB,
    submitted_ms INTEGER NOT NULL,
    ended_ms INTEGER,
    evaluated INTEGER NOT NULL DEFAULT 0,
    total INTEGER NOT NULL,
    error BLOB,
    result BLOB,
    matrix BLOB
);
CREATE INDEX jobs_by_cache_key ON jobs (cache_key) WHERE state = 'done';
CREATE INDEX jobs_by_request_id ON jobs (request_id) WHERE request_id IS NOT NULL;
CREATE INDEX jobs_by_submitted ON jobs (submitted_ms);
CREATE INDEX jobs_by_part ON jobs (part_hash);
CREATE TABLE shards (
    job_id TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    round INTEGER NOT NULL,
    first_index INTEGER NOT NULL,
    end_index INTEGER NOT NULL,
    answer BLOB NOT NULL,
    PRIMARY KEY (job_id, round, first_index)
) WITHOUT ROWID;
";

/// Where a store lives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StoreLocation {
    /// A file (created with its directory if missing).
    File(PathBuf),
    /// Throwaway: gone with the process (`--store :memory:`).
    Memory,
}

impl StoreLocation {
    /// `:memory:` or a path.
    pub fn parse(text: &str) -> StoreLocation {
        match text {
            ":memory:" => StoreLocation::Memory,
            path => StoreLocation::File(PathBuf::from(path)),
        }
    }

    /// The default: `grasp/jobs.sqlite` under the user's data directory
    /// (`$XDG_DATA_HOME` or `~/.local/share` on Linux).
    pub fn default_file() -> Option<PathBuf> {
        dirs::data_dir().map(|dir| dir.join("grasp").join("jobs.sqlite"))
    }
}

impl std::fmt::Display for StoreLocation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StoreLocation::File(path) => write!(f, "{}", path.display()),
            StoreLocation::Memory => f.write_str(":memory:"),
        }
    }
}

/// Why the store could not be used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error(
        "the job store {path} is in use by another coordinator (it holds {lock}); stop it or give another --store"
    )]
    Locked { path: PathBuf, lock: PathBuf },
    #[error("{path} is not a grasp job store: {reason}")]
    Foreign { path: PathBuf, reason: String },
    #[error(
        "the job store {path} has schema version {found}, newer than this grasp's {SCHEMA_VERSION}: use a newer grasp or another --store"
    )]
    Newer { path: PathBuf, found: i64 },
    #[error("no job store at {0}")]
    Missing(PathBuf),
    #[error("cannot open the job store {path}: {reason}")]
    Open { path: PathBuf, reason: String },
    /// A write failed (a full disk, a read-only file): nothing of it was recorded.
    #[error("the job store cannot record: {0}")]
    Write(String),
    #[error("cannot read the job store: {0}")]
    Read(String),
    #[error("no job {0:?} in the store")]
    NotFound(String),
    #[error("job {0} has not ended: cancel it first")]
    Unfinished(String),
}

/// What kind of job a record holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobKind {
    Plan,
    Simulation,
}

impl JobKind {
    pub fn name(self) -> &'static str {
        match self {
            JobKind::Plan => "plan",
            JobKind::Simulation => "simulation",
        }
    }

    fn parse(text: &str) -> Option<JobKind> {
        match text {
            "plan" => Some(JobKind::Plan),
            "simulation" => Some(JobKind::Simulation),
            _ => None,
        }
    }
}

/// Where a stored job is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoredState {
    /// Admitted and not ended: a restarted coordinator resumes it.
    Running,
    Done,
    Failed,
    Cancelled,
}

impl StoredState {
    pub fn name(self) -> &'static str {
        match self {
            StoredState::Running => "running",
            StoredState::Done => "done",
            StoredState::Failed => "failed",
            StoredState::Cancelled => "cancelled",
        }
    }

    /// A state by its name, as `grasp jobs list --state` takes it.
    pub fn parse(text: &str) -> Option<StoredState> {
        [
            StoredState::Running,
            StoredState::Done,
            StoredState::Failed,
            StoredState::Cancelled,
        ]
        .into_iter()
        .find(|state| state.name() == text)
    }
}

/// A job as admitted, to be written.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub id: String,
    pub kind: JobKind,
    /// The resolved request: a canonical `SubmitPlanRequest` or `SubmitSimulationRequest`.
    pub spec: Vec<u8>,
    /// The matrix file rides in the result (v1).
    pub matrix_in_result: bool,
    pub cache_key: String,
    pub part_hash: String,
    pub part_name: String,
    /// The client's request id and the request it came with.
    pub request: Option<(String, Vec<u8>)>,
    pub total: u64,
    pub submitted_ms: i64,
}

/// A job's line in a listing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobSummary {
    pub id: String,
    pub kind: JobKind,
    pub state: StoredState,
    pub part_name: String,
    pub part_hash: String,
    pub submitted_ms: i64,
    pub ended_ms: Option<i64>,
    pub evaluated: u64,
    pub total: u64,
}

/// A whole stored job.
#[derive(Debug, Clone)]
pub struct JobRecord {
    pub summary: JobSummary,
    pub spec: Vec<u8>,
    pub matrix_in_result: bool,
    pub cache_key: String,
    pub request: Option<(String, Vec<u8>)>,
    /// An encoded `JobError`, when failed or cancelled.
    pub error: Option<Vec<u8>>,
    /// An encoded `PlanResult` (with its files) or `SimulationResult`, when done.
    pub result: Option<Vec<u8>>,
    /// An encoded `MatrixChunk` holding the whole matrix, when kept.
    pub matrix: Option<Vec<u8>>,
}

/// How a job ended, to be written.
#[derive(Debug, Clone)]
pub enum Ending {
    Done {
        result: Vec<u8>,
        matrix: Option<Vec<u8>>,
    },
    Failed {
        error: Vec<u8>,
    },
    Cancelled {
        error: Vec<u8>,
    },
}

/// One recorded shard answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredShard {
    pub round: u32,
    pub first: u64,
    pub end: u64,
    pub answer: Vec<u8>,
}

/// Which jobs a listing shows.
#[derive(Debug, Clone, Default)]
pub struct JobFilter {
    pub state: Option<StoredState>,
    /// Jobs whose part hash starts with this.
    pub part_hash: Option<String>,
    /// Submitted at or after / before these times (ms since the Unix epoch).
    pub since_ms: Option<i64>,
    pub until_ms: Option<i64>,
    /// At most this many, newest first (at most [`MAX_LISTED_JOBS`]).
    pub limit: Option<usize>,
}

/// An open job store.
#[derive(Debug)]
pub struct Store {
    connection: Mutex<Connection>,
    location: StoreLocation,
    /// Held while the store is open for a coordinator: a second one cannot take it.
    _lock: Option<File>,
}

/// Milliseconds since the Unix epoch, now.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

fn write_error(error: rusqlite::Error) -> StoreError {
    StoreError::Write(error.to_string())
}

fn read_error(error: rusqlite::Error) -> StoreError {
    StoreError::Read(error.to_string())
}

fn to_i64(value: u64) -> i64 {
    i64::try_from(value).unwrap_or(i64::MAX)
}

impl Store {
    /// Open (or create) the store a coordinator runs on, taking its lock.
    pub fn open(location: &StoreLocation) -> Result<Store, StoreError> {
        match location {
            StoreLocation::Memory => {
                let connection = Connection::open_in_memory().map_err(|e| StoreError::Open {
                    path: PathBuf::from(":memory:"),
                    reason: e.to_string(),
                })?;
                Store::prepare(connection, location.clone(), None, true)
            }
            StoreLocation::File(path) => {
                let open_error = |reason: String| StoreError::Open {
                    path: path.clone(),
                    reason,
                };
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| open_error(e.to_string()))?;
                }
                let lock = take_lock(path)?;
                let connection = Connection::open(path).map_err(|e| foreign_or_open(path, e))?;
                Store::prepare(connection, location.clone(), Some(lock), true)
            }
        }
    }

    /// Open an existing store file beside its coordinator (if one runs), without its lock:
    /// for `grasp jobs`.
    pub fn open_existing(path: &Path) -> Result<Store, StoreError> {
        if !path.is_file() {
            return Err(StoreError::Missing(path.to_owned()));
        }
        let connection = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|e| foreign_or_open(path, e))?;
        Store::prepare(
            connection,
            StoreLocation::File(path.to_owned()),
            None,
            false,
        )
    }

    /// Check the file is a store of a version this grasp reads: with `create` (the
    /// coordinator's open), creating the schema in an empty one and checking every page.
    fn prepare(
        connection: Connection,
        location: StoreLocation,
        lock: Option<File>,
        create: bool,
    ) -> Result<Store, StoreError> {
        let path = match &location {
            StoreLocation::File(path) => path.clone(),
            StoreLocation::Memory => PathBuf::from(":memory:"),
        };
        let foreign = |reason: String| StoreError::Foreign {
            path: path.clone(),
            reason,
        };
        connection
            .busy_timeout(BUSY_TIMEOUT)
            .map_err(|e| foreign(e.to_string()))?;
        let read = |sql: &str| -> Result<i64, StoreError> {
            connection
                .query_row(sql, [], |row| row.get(0))
                .map_err(|e| foreign(e.to_string()))
        };
        let application_id = read("PRAGMA application_id")?;
        let version = read("PRAGMA user_version")?;
        let tables = read("SELECT count(*) FROM sqlite_master")?;
        if application_id != APPLICATION_ID {
            if application_id != 0 || tables > 0 || !create {
                return Err(foreign(if tables > 0 {
                    "an SQLite database of another program".to_owned()
                } else {
                    "an empty database".to_owned()
                }));
            }
            connection
                .execute_batch(&format!(
                    "PRAGMA journal_mode = WAL;
                     BEGIN;
                     {SCHEMA}
                     PRAGMA application_id = {APPLICATION_ID};
                     PRAGMA user_version = {SCHEMA_VERSION};
                     COMMIT;"
                ))
                .map_err(|e| StoreError::Open {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
        } else if version > SCHEMA_VERSION {
            return Err(StoreError::Newer {
                path,
                found: version,
            });
        } else if version < SCHEMA_VERSION {
            return Err(foreign(format!(
                "schema version {version}, which this grasp does not know"
            )));
        }
        connection
            .execute_batch(
                "PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;",
            )
            .map_err(|e| foreign(e.to_string()))?;
        // A damaged file can pass the header checks: the coordinator's open reads every page
        // once (a quick check); a reader beside it (`grasp jobs`) does not pay for that on
        // every call, and meets damage as a read error.
        if create {
            let check: String = connection
                .query_row("PRAGMA quick_check", [], |row| row.get(0))
                .map_err(|e| foreign(e.to_string()))?;
            if check != "ok" {
                return Err(foreign(format!("damaged ({check})")));
            }
        }
        Ok(Store {
            connection: Mutex::new(connection),
            location,
            _lock: lock,
        })
    }

    pub fn location(&self) -> &StoreLocation {
        &self.location
    }

    fn connection(&self) -> MutexGuard<'_, Connection> {
        // A panic while holding the connection leaves SQLite's own state consistent (an open
        // transaction is rolled back when its guard drops).
        self.connection
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Cap the file at about `bytes` (SQLite's page count): a write beyond it fails as a full
    /// disk would.
    pub fn limit_size(&self, bytes: u64) -> Result<(), StoreError> {
        let connection = self.connection();
        let page: i64 = connection
            .query_row("PRAGMA page_size", [], |row| row.get(0))
            .map_err(read_error)?;
        let pages = (to_i64(bytes) / page.max(1)).max(1);
        connection
            .query_row(&format!("PRAGMA max_page_count = {pages}"), [], |_| Ok(()))
            .map_err(write_error)
    }

    /// Write an admitted job.
    pub fn insert_job(&self, job: &NewJob) -> Result<(), StoreError> {
        let (request_id, request) = job.request.clone().unzip();
        self.connection()
            .execute(
                "INSERT INTO jobs (id, kind, state, spec, matrix_in_result, cache_key, part_hash,
                     part_name, request_id, request, submitted_ms, total)
                 VALUES (?1, ?2, 'running', ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                params![
                    job.id,
                    job.kind.name(),
                    job.spec,
                    job.matrix_in_result,
                    job.cache_key,
                    job.part_hash,
                    job.part_name,
                    request_id,
                    request,
                    job.submitted_ms,
                    to_i64(job.total),
                ],
            )
            .map_err(write_error)?;
        Ok(())
    }

    /// Record finished shards' answers (of any jobs; a copy already recorded is kept as it
    /// is), all in one transaction: all of them or none.
    pub fn record_shards(&self, shards: &[(&str, &StoredShard)]) -> Result<(), StoreError> {
        let mut connection = self.connection();
        let transaction = connection.transaction().map_err(write_error)?;
        {
            let mut insert = transaction
                .prepare_cached(
                    "INSERT OR IGNORE INTO shards (job_id, round, first_index, end_index, answer)
                     VALUES (?1, ?2, ?3, ?4, ?5)",
                )
                .map_err(write_error)?;
            for (job_id, shard) in shards {
                insert
                    .execute(params![
                        job_id,
                        shard.round,
                        to_i64(shard.first),
                        to_i64(shard.end),
                        shard.answer
                    ])
                    .map_err(write_error)?;
            }
        }
        transaction.commit().map_err(write_error)
    }

    /// Record one finished shard's answer.
    pub fn record_shard(&self, job_id: &str, shard: &StoredShard) -> Result<(), StoreError> {
        self.record_shards(&[(job_id, shard)])
    }

    /// The shard answers recorded for a job, by round and index.
    pub fn shards(&self, job_id: &str) -> Result<Vec<StoredShard>, StoreError> {
        let connection = self.connection();
        let mut statement = connection
            .prepare(
                "SELECT round, first_index, end_index, answer FROM shards WHERE job_id = ?1
                 ORDER BY round, first_index",
            )
            .map_err(read_error)?;
        let rows = statement
            .query_map([job_id], |row| {
                Ok(StoredShard {
                    round: row.get(0)?,
                    first: row.get::<_, i64>(1)?.max(0) as u64,
                    end: row.get::<_, i64>(2)?.max(0) as u64,
                    answer: row.get(3)?,
                })
            })
            .map_err(read_error)?;
        rows.collect::<Result<_, _>>().map_err(read_error)
    }

    /// Rows of a job's recorded shards (its progress while it runs).
    pub fn recorded_rows(&self, job_id: &str) -> Result<u64, StoreError> {
        self.connection()
            .query_row(
                "SELECT coalesce(sum(end_index - first_index), 0) FROM shards WHERE job_id = ?1",
                [job_id],
                |row| row.get::<_, i64>(0),
            )
            .map(|n| n.max(0) as u64)
            .map_err(read_error)
    }

    /// How many shard answers are recorded for a job.
    pub fn shard_count(&self, job_id: &str) -> Result<u64, StoreError> {
        self.connection()
            .query_row(
                "SELECT count(*) FROM shards WHERE job_id = ?1",
                [job_id],
                |row| row.get::<_, i64>(0),
            )
            .map(|n| n.max(0) as u64)
            .map_err(read_error)
    }

    /// Write how a job ended, and drop its shard answers, in one transaction.
    pub fn finish(&self, job_id: &str, ending: &Ending, evaluated: u64) -> Result<(), StoreError> {
        let (state, error, result, matrix) = match ending {
            Ending::Done { result, matrix } => {
                (StoredState::Done, None, Some(result), matrix.as_ref())
            }
            Ending::Failed { error } => (StoredState::Failed, Some(error), None, None),
            Ending::Cancelled { error } => (StoredState::Cancelled, Some(error), None, None),
        };
        let mut connection = self.connection();
        let transaction = connection.transaction().map_err(write_error)?;
        transaction
            .execute(
                "UPDATE jobs SET state = ?2, error = ?3, result = ?4, matrix = ?5, ended_ms = ?6,
                     evaluated = max(evaluated, ?7)
                 WHERE id = ?1",
                params![
                    job_id,
                    state.name(),
                    error,
                    result,
                    matrix,
                    now_ms(),
                    to_i64(evaluated)
                ],
            )
            .map_err(write_error)?;
        transaction
            .execute("DELETE FROM shards WHERE job_id = ?1", [job_id])
            .map_err(write_error)?;
        transaction.commit().map_err(write_error)
    }

    const RECORD_COLUMNS: &str = concat!(
        "id, kind, state, part_name, part_hash, submitted_ms, ended_ms, ",
        evaluated_column!(),
        ", total, spec, matrix_in_result, cache_key, request_id, request, error, result, matrix"
    );

    fn records(
        &self,
        condition: &str,
        parameters: impl rusqlite::Params,
    ) -> Result<Vec<JobRecord>, StoreError> {
        let connection = self.connection();
        let mut statement = connection
            .prepare(&format!(
                "SELECT {} FROM jobs WHERE {condition} ORDER BY submitted_ms, id",
                Store::RECORD_COLUMNS
            ))
            .map_err(read_error)?;
        let rows = statement
            .query_map(parameters, |row| {
                let request_id: Option<String> = row.get(12)?;
                let request: Option<Vec<u8>> = row.get(13)?;
                Ok(JobRecord {
                    summary: summary_of(row)?,
                    spec: row.get(9)?,
                    matrix_in_result: row.get(10)?,
                    cache_key: row.get(11)?,
                    request: request_id.zip(request),
                    error: row.get(14)?,
                    result: row.get(15)?,
                    matrix: row.get(16)?,
                })
            })
            .map_err(read_error)?;
        rows.collect::<Result<_, _>>().map_err(read_error)
    }

    /// Every job that has not ended: what a restarted coordinator resumes.
    pub fn unfinished(&self) -> Result<Vec<JobRecord>, StoreError> {
        self.records("state = 'running'", [])
    }

    /// One whole job.
    pub fn job(&self, job_id: &str) -> Result<Option<JobRecord>, StoreError> {
        Ok(self.records("id = ?1", [job_id])?.pop())
    }

    /// The job a client's request id started, if any.
    pub fn by_request_id(&self, request_id: &str) -> Result<Option<JobRecord>, StoreError> {
        Ok(self.records("request_id = ?1", [request_id])?.pop())
    }

    /// The newest finished job with this cache key.
    pub fn cached(&self, cache_key: &str) -> Result<Option<JobRecord>, StoreError> {
        Ok(self
            .records("cache_key = ?1 AND state = 'done'", [cache_key])?
            .pop())
    }

    /// Jobs matching `filter`, newest first, without their requests and results.
    pub fn list(&self, filter: &JobFilter) -> Result<Vec<JobSummary>, StoreError> {
        let limit = filter.limit.unwrap_or(MAX_LISTED_JOBS).min(MAX_LISTED_JOBS);
        // The part hash is hex: a prefix needs no escaping of LIKE's wildcards once checked.
        let part_prefix = filter
            .part_hash
            .as_deref()
            .filter(|p| p.bytes().all(|b| b.is_ascii_hexdigit()))
            .map(|p| format!("{}%", p.to_ascii_lowercase()));
        if filter.part_hash.is_some() && part_prefix.is_none() {
            return Ok(Vec::new());
        }
        let connection = self.connection();
        let mut statement = connection
            .prepare(concat!(
                "SELECT id, kind, state, part_name, part_hash, submitted_ms, ended_ms, ",
                evaluated_column!(),
                ", total
                 FROM jobs
                 WHERE (?1 IS NULL OR state = ?1) AND (?2 IS NULL OR part_hash LIKE ?2)
                     AND (?3 IS NULL OR submitted_ms >= ?3) AND (?4 IS NULL OR submitted_ms < ?4)
                 ORDER BY submitted_ms DESC, id DESC LIMIT ?5"
            ))
            .map_err(read_error)?;
        let rows = statement
            .query_map(
                params![
                    filter.state.map(StoredState::name),
                    part_prefix,
                    filter.since_ms,
                    filter.until_ms,
                    limit as i64
                ],
                summary_of,
            )
            .map_err(read_error)?;
        rows.collect::<Result<_, _>>().map_err(read_error)
    }

    /// Delete an ended job.
    pub fn delete(&self, job_id: &str) -> Result<(), StoreError> {
        let connection = self.connection();
        let state: Option<String> = connection
            .query_row("SELECT state FROM jobs WHERE id = ?1", [job_id], |row| {
                row.get(0)
            })
            .optional()
            .map_err(read_error)?;
        match state.as_deref() {
            None => Err(StoreError::NotFound(job_id.to_owned())),
            Some("running") => Err(StoreError::Unfinished(job_id.to_owned())),
            Some(_) => connection
                .execute("DELETE FROM jobs WHERE id = ?1", [job_id])
                .map(drop)
                .map_err(write_error),
        }
    }

    /// Delete every ended job that ended before `before_ms`; how many went.
    pub fn gc(&self, before_ms: i64) -> Result<u64, StoreError> {
        self.connection()
            .execute(
                "DELETE FROM jobs WHERE state != 'running' AND ended_ms < ?1",
                [before_ms],
            )
            .map(|n| n as u64)
            .map_err(write_error)
    }
}

/// A summary from the first nine columns of a jobs row.
fn summary_of(row: &rusqlite::Row<'_>) -> rusqlite::Result<JobSummary> {
    Ok(JobSummary {
        id: row.get(0)?,
        kind: row.get(1)?,
        state: row.get(2)?,
        part_name: row.get(3)?,
        part_hash: row.get(4)?,
        submitted_ms: row.get(5)?,
        ended_ms: row.get(6)?,
        evaluated: row.get::<_, i64>(7)?.max(0) as u64,
        total: row.get::<_, i64>(8)?.max(0) as u64,
    })
}

/// A kind or a state the store does not know: its damage, reported as such.
fn unknown(what: &str, text: &str) -> rusqlite::types::FromSqlError {
    rusqlite::types::FromSqlError::Other(format!("unknown job {what} {text:?}").into())
}

impl rusqlite::types::FromSql for JobKind {
    fn column_result(value: rusqlite::types::ValueRef<'_>) -> rusqlite::types::FromSqlResult<Self> {
        let text = value.as_str()?;
        JobKind::parse(text).ok_or_else(|| unknown("kind", text))
    }
}

impl rusqlite::types::FromSql for StoredState {
    fn column_result(value: rusqlite::types::ValueRef<'_>) -> rusqlite::types::FromSqlResult<Self> {
        let text = value.as_str()?;
        StoredState::parse(text).ok_or_else(|| unknown("state", text))
    }
}

/// Take the store's lock file, or say who holds it.
fn take_lock(path: &Path) -> Result<File, StoreError> {
    let mut lock_path = path.as_os_str().to_owned();
    lock_path.push(".lock");
    let lock_path = PathBuf::from(lock_path);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .map_err(|e| StoreError::Open {
            path: path.to_owned(),
            reason: format!("cannot create its lock file {}: {e}", lock_path.display()),
        })?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(StoreError::Locked {
            path: path.to_owned(),
            lock: lock_path,
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(StoreError::Open {
            path: path.to_owned(),
            reason: format!("cannot lock {}: {e}", lock_path.display()),
        }),
    }
}

/// An open error: a file SQLite does not recognise is foreign, anything else cannot be opened.
fn foreign_or_open(path: &Path, error: rusqlite::Error) -> StoreError {
    match error.sqlite_error_code() {
        Some(rusqlite::ErrorCode::NotADatabase) => StoreError::Foreign {
            path: path.to_owned(),
            reason: error.to_string(),
        },
        _ => StoreError::Open {
            path: path.to_owned(),
            reason: error.to_string(),
        },
    }
}

#[cfg(test)]
mod tests;
