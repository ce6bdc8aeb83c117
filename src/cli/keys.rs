//! `spinrate keys create|list|revoke`: the service's API keys, in its data directory's database
//! or the shared PostgreSQL database (`--database-url`).
//!
//! Works while the service runs (SQLite takes the two writers; the folder lock is the
//! server's and is not needed here), and before its first start: creating the first key is
//! how a server that listens beyond loopback is set up.

use std::path::{Path, PathBuf};

use crate::service::access::{new_token, token_sha256};
use crate::service::job::timestamp_now;
use crate::service::store::{ApiKey, JobStore, KeyLimits, NewKey, PostgresStore, SqliteStore};

#[derive(Debug, clap::Args)]
pub struct KeysArgs {
    /// The service's data directory.
    #[arg(
        long,
        env = "SPINRATE_DATA_DIR",
        default_value = "./data",
        global = true
    )]
    pub data_dir: PathBuf,
    /// The shared PostgreSQL database of a scaled-out service, instead of the data directory.
    #[arg(long, env = "SPINRATE_DATABASE_URL", global = true)]
    pub database_url: Option<String>,
    #[command(subcommand)]
    pub action: KeysAction,
}

#[derive(Debug, clap::Subcommand)]
pub enum KeysAction {
    /// Create a key and print its token (shown this once; only its hash is stored).
    Create {
        /// A unique name saying who holds it, e.g. `phone-app` or `ci`.
        #[arg(long)]
        name: String,
        /// It sees every job and reaches /metrics.
        #[arg(long)]
        admin: bool,
        /// Uploads it may make per minute.
        #[arg(long, default_value_t = 30)]
        uploads_per_minute: u32,
        /// Jobs it may have queued or running at once.
        #[arg(long, default_value_t = 10)]
        max_jobs_in_flight: u32,
    },
    /// List every key (never their tokens).
    List,
    /// Revoke a key by id or name: its requests get 401 from now on; its jobs stay.
    Revoke { key: String },
}

pub fn run(args: KeysArgs) -> i32 {
    match execute(&args.data_dir, args.database_url.as_deref(), args.action) {
        Ok(()) => 0,
        Err(message) => {
            eprintln!("spinrate keys: {message}");
            1
        }
    }
}

fn open_store(data_dir: &Path, database_url: Option<&str>) -> Result<Box<dyn JobStore>, String> {
    if let Some(url) = database_url {
        return Ok(Box::new(
            PostgresStore::open(url).map_err(|e| e.to_string())?,
        ));
    }
    std::fs::create_dir_all(data_dir)
        .map_err(|e| format!("data directory {}: {e}", data_dir.display()))?;
    let store = SqliteStore::open(&data_dir.join("spinrate.db")).map_err(|e| e.to_string())?;
    Ok(Box::new(store))
}

fn execute(data_dir: &Path, database_url: Option<&str>, action: KeysAction) -> Result<(), String> {
    let store = open_store(data_dir, database_url)?;
    match action {
        KeysAction::Create {
            name,
            admin,
            uploads_per_minute,
            max_jobs_in_flight,
        } => {
            let name = name.trim().to_owned();
            if name.is_empty() || name.len() > 100 {
                return Err("--name must be 1–100 characters".into());
            }
            if uploads_per_minute == 0 || max_jobs_in_flight == 0 {
                return Err(
                    "--uploads-per-minute and --max-jobs-in-flight must be at least 1".into(),
                );
            }
            let token = new_token().map_err(|e| format!("no random source: {e}"))?;
            let key = NewKey {
                name,
                token_sha256: token_sha256(&token),
                admin,
                limits: KeyLimits {
                    uploads_per_minute,
                    max_jobs_in_flight,
                },
                created_at: timestamp_now(),
            };
            let created = store
                .create_key(&key)
                .map_err(|e| e.to_string())?
                .ok_or_else(|| format!("a key named {:?} exists already", key.name))?;
            eprintln!(
                "created {} key {} ({}); its token, shown only now:",
                if created.admin { "an admin" } else { "a" },
                created.name,
                created.id
            );
            println!("{token}");
        }
        KeysAction::List => {
            let keys = store.list_keys().map_err(|e| e.to_string())?;
            println!(
                "{:<36}  {:<20} {:<5} {:>11} {:>9}  {:<24}  revoked",
                "id", "name", "admin", "uploads/min", "in flight", "created"
            );
            for key in keys {
                print_key(&key);
            }
        }
        KeysAction::Revoke { key } => {
            let revoked = store
                .revoke_key(&key, &timestamp_now())
                .map_err(|e| e.to_string())?
                .ok_or_else(|| format!("no active key with id or name {key:?}"))?;
            println!("revoked {} ({})", revoked.name, revoked.id);
        }
    }
    Ok(())
}

fn print_key(key: &ApiKey) {
    println!(
        "{:<36}  {:<20} {:<5} {:>11} {:>9}  {:<24}  {}",
        key.id,
        key.name,
        if key.admin { "yes" } else { "no" },
        key.limits.uploads_per_minute,
        key.limits.max_jobs_in_flight,
        key.created_at,
        key.revoked_at.as_deref().unwrap_or("-")
    );
}
