//! API keys in the database: created with a token shown once (only its SHA-256 is kept),
//! listed, revoked, and looked up by that hash on every request.

use uuid::Uuid;

use super::StoreError;

/// What one key may do at most.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeyLimits {
    pub uploads_per_minute: u32,
    pub max_jobs_in_flight: u32,
}

/// A stored key (never its token).
#[derive(Debug, Clone, PartialEq)]
pub struct ApiKey {
    pub id: Uuid,
    pub name: String,
    pub admin: bool,
    pub limits: KeyLimits,
    pub created_at: String,
    pub revoked_at: Option<String>,
}

/// A key to store: its token is already hashed.
#[derive(Debug, Clone)]
pub struct NewKey {
    pub name: String,
    pub token_sha256: String,
    pub admin: bool,
    pub limits: KeyLimits,
    pub created_at: String,
}

/// The keys' part of a [`super::JobStore`].
pub trait KeyStore {
    /// Stores a new key; `None` when its name is taken.
    fn create_key(&self, key: &NewKey) -> Result<Option<ApiKey>, StoreError>;
    /// Every key, revoked ones included, oldest first.
    fn list_keys(&self) -> Result<Vec<ApiKey>, StoreError>;
    /// Revokes the key with this id or name; `None` when there is none (or it already was).
    fn revoke_key(&self, id_or_name: &str, now: &str) -> Result<Option<ApiKey>, StoreError>;
    /// The active (not revoked) key whose token has this SHA-256.
    fn active_key(&self, token_sha256: &str) -> Result<Option<ApiKey>, StoreError>;
    fn active_key_count(&self) -> Result<usize, StoreError>;
    /// Jobs of this key still queued or running.
    fn jobs_in_flight(&self, owner: Uuid) -> Result<usize, StoreError>;
}
