//! [`KeyStore`] on SQLite.

use rusqlite::{OptionalExtension, Row, params};
use uuid::Uuid;

use super::keys::{ApiKey, KeyStore, NewKey};
use super::{KEY_COLUMNS, RawKey, SqliteStore, StoreError};

impl KeyStore for SqliteStore {
    /// Stores a new key; `None` when its name is taken.
    fn create_key(&self, key: &NewKey) -> Result<Option<ApiKey>, StoreError> {
        self.with_conn(|conn| {
            let id = Uuid::now_v7();
            let inserted = conn.execute(
                "INSERT INTO api_keys (id, name, token_sha256, admin, uploads_per_minute, \
                 max_jobs_in_flight, created_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7) \
                 ON CONFLICT (name) DO NOTHING",
                params![
                    id.to_string(),
                    key.name,
                    key.token_sha256,
                    key.admin,
                    key.limits.uploads_per_minute,
                    key.limits.max_jobs_in_flight,
                    key.created_at,
                ],
            )?;
            if inserted == 0 {
                return Ok(None);
            }
            let sql = format!("SELECT {KEY_COLUMNS} FROM api_keys WHERE id = ?1");
            conn.query_row(&sql, [id.to_string()], read_key)?.map(Some)
        })
    }

    /// Every key, revoked ones included, oldest first.
    fn list_keys(&self) -> Result<Vec<ApiKey>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!("SELECT {KEY_COLUMNS} FROM api_keys ORDER BY created_at, id");
            let mut statement = conn.prepare(&sql)?;
            let rows = statement.query_map([], read_key)?;
            rows.map(|row| row?).collect()
        })
    }

    /// Revokes the key with this id or name; `None` when there is none (or it already was).
    fn revoke_key(&self, id_or_name: &str, now: &str) -> Result<Option<ApiKey>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!(
                "UPDATE api_keys SET revoked_at = ?2 \
                 WHERE (id = ?1 OR name = ?1) AND revoked_at IS NULL RETURNING {KEY_COLUMNS}"
            );
            conn.query_row(&sql, params![id_or_name, now], read_key)
                .optional()?
                .transpose()
        })
    }

    /// The active (not revoked) key whose token has this SHA-256.
    fn active_key(&self, token_sha256: &str) -> Result<Option<ApiKey>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!(
                "SELECT {KEY_COLUMNS} FROM api_keys \
                 WHERE token_sha256 = ?1 AND revoked_at IS NULL"
            );
            conn.prepare_cached(&sql)?
                .query_row([token_sha256], read_key)
                .optional()?
                .transpose()
        })
    }

    fn active_key_count(&self) -> Result<usize, StoreError> {
        self.with_conn(|conn| {
            let count: i64 = conn.query_row(
                "SELECT COUNT(*) FROM api_keys WHERE revoked_at IS NULL",
                [],
                |r| r.get(0),
            )?;
            Ok(count as usize)
        })
    }

    /// Jobs of this key still queued or running.
    fn jobs_in_flight(&self, owner: Uuid) -> Result<usize, StoreError> {
        self.with_conn(|conn| {
            let count: i64 = conn
                .prepare_cached(
                    "SELECT COUNT(*) FROM jobs WHERE owner_key_id = ?1 \
                     AND status IN ('queued', 'running')",
                )?
                .query_row([owner.to_string()], |r| r.get(0))?;
            Ok(count as usize)
        })
    }
}

fn read_key(row: &Row<'_>) -> rusqlite::Result<Result<ApiKey, StoreError>> {
    let raw = RawKey {
        id: row.get(0)?,
        name: row.get(1)?,
        admin: row.get(2)?,
        uploads_per_minute: row.get(3)?,
        max_jobs_in_flight: row.get(4)?,
        created_at: row.get(5)?,
        revoked_at: row.get(6)?,
    };
    Ok(raw.parse())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::store::KeyLimits;

    fn new_key(name: &str, hash: &str) -> NewKey {
        NewKey {
            name: name.into(),
            token_sha256: hash.into(),
            admin: false,
            limits: KeyLimits {
                uploads_per_minute: 10,
                max_jobs_in_flight: 2,
            },
            created_at: "2026-01-01T00:00:00.000Z".into(),
        }
    }

    #[test]
    fn keys_are_found_by_hash_until_revoked_and_names_are_unique() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let app = store.create_key(&new_key("app", "aa")).unwrap().unwrap();
        assert!(store.create_key(&new_key("app", "bb")).unwrap().is_none());
        assert_eq!(store.active_key("aa").unwrap().as_ref(), Some(&app));
        assert!(store.active_key("bb").unwrap().is_none());
        assert_eq!(store.active_key_count().unwrap(), 1);

        let revoked = store.revoke_key("app", "2026-01-02T00:00:00.000Z").unwrap();
        assert_eq!(revoked.map(|k| k.id), Some(app.id));
        assert!(store.active_key("aa").unwrap().is_none());
        assert!(
            store
                .revoke_key(&app.id.to_string(), "x")
                .unwrap()
                .is_none()
        );
        assert_eq!(store.active_key_count().unwrap(), 0);
        let listed = store.list_keys().unwrap();
        assert_eq!(listed.len(), 1);
        assert!(listed[0].revoked_at.is_some());
    }
}
