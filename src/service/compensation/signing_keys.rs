//! The service's Ed25519 signing keys: created at first start in `<data>/signing/` (directory
//! 0700, each key file 0600), the current one named by `<data>/signing/current` — or, where the
//! database holds them (PostgreSQL: every replica signs with the same keys), in its
//! `signing_keys` table. Rotation adds a key and makes it current; older keys stay listed so
//! that units trusting them by id keep verifying what those keys signed.

use crate::signing::{self, SignedFields};
use crate::store::Store;
use anyhow::{Context, Result, bail};
use ed25519_dalek::{SigningKey, VerifyingKey};
use std::io::Write;
use std::path::{Path, PathBuf};

pub struct SigningKeys {
    current: SigningKey,
    current_id: String,
    /// Every key of the directory, by id (the current one included).
    all: Vec<(String, VerifyingKey)>,
}

/// Stored keys: each one's id as stored, and its Ed25519 seed.
type Seeds = Vec<(String, [u8; 32])>;

fn dir_of(data: &Path) -> PathBuf {
    data.join("signing")
}

/// Writes `bytes` to `path` with mode 0600, durably (temp file, fsync, rename, fsync dir).
fn write_private(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(0o600);
    }
    let mut f = o
        .open(&tmp)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    f.write_all(bytes)?;
    f.sync_all()?;
    std::fs::rename(&tmp, path)?;
    if let Some(d) = path.parent() {
        std::fs::File::open(d)?.sync_all()?;
    }
    Ok(())
}

fn read_seed(path: &Path) -> Result<[u8; 32]> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_seed(&text)
        .with_context(|| format!("{} is not a 64-hex-digit Ed25519 seed", path.display()))
}

fn parse_seed(text: &str) -> Result<[u8; 32]> {
    let mut seed = [0u8; 32];
    hex::decode_to_slice(text.trim(), &mut seed)?;
    Ok(seed)
}

/// A fresh key: its id and its seed.
fn new_key() -> (String, [u8; 32]) {
    let seed = crate::secret::random_bytes::<32>();
    let id = signing::key_id_of(&signing::signing_key(&seed).verifying_key());
    (id, seed)
}

impl SigningKeys {
    /// Opens the keys of `data`, creating the first one when there is none.
    pub fn open_or_create(data: &Path) -> Result<SigningKeys> {
        let dir = dir_of(data);
        if !dir.join("current").exists() {
            Self::rotate(data)?;
        }
        Self::open(data)
    }

    fn open(data: &Path) -> Result<SigningKeys> {
        let (current_id, seeds) = Self::seeds_in(data)?;
        Self::from_seeds(&current_id, seeds)
            .with_context(|| format!("the signing keys of {}", dir_of(data).display()))
    }

    /// The keys of the data directory `data` as stored: the current one's id, and every key
    /// (id as named, seed) in name order.
    fn seeds_in(data: &Path) -> Result<(String, Seeds)> {
        let dir = dir_of(data);
        let current_id = std::fs::read_to_string(dir.join("current"))?
            .trim()
            .to_string();
        let mut names: Vec<_> = std::fs::read_dir(&dir)?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "ed25519"))
            .collect();
        names.sort();
        let mut seeds = Vec::new();
        for p in names {
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            seeds.push((name, read_seed(&p)?));
        }
        Ok((current_id, seeds))
    }

    /// Moves the keys of the data directory `data` into the database (`migrate-store --to`),
    /// the current one current there, unless the database holds keys already; how many moved.
    /// Units keep verifying by the ids they trust.
    pub async fn move_into(data: &Path, store: &dyn Store) -> Result<usize> {
        if !dir_of(data).join("current").exists() || !store.signing_keys().await?.is_empty() {
            return Ok(0);
        }
        let (current_id, seeds) = Self::seeds_in(data)?;
        // Checked whole before any is stored; each one added becomes current, so the
        // current one goes last.
        Self::from_seeds(&current_id, seeds.clone())?;
        let (current, older): (Vec<_>, Vec<_>) =
            seeds.into_iter().partition(|(id, _)| *id == current_id);
        for (id, seed) in older.iter().chain(current.iter()) {
            store.add_signing_key(id, &hex::encode(seed), false).await?;
        }
        Ok(older.len() + current.len())
    }

    /// The keys of `seeds` (each under the id it was stored by, which must be its own), the
    /// one named `current_id` signing.
    fn from_seeds(current_id: &str, seeds: Seeds) -> Result<SigningKeys> {
        let mut all = Vec::new();
        let mut current = None;
        for (named, seed) in seeds {
            let key = signing::signing_key(&seed);
            let id = signing::key_id_of(&key.verifying_key());
            if named != id {
                bail!("the key stored as {named} is key {id}");
            }
            if id == current_id {
                current = Some(key.clone());
            }
            all.push((id, key.verifying_key()));
        }
        let Some(current) = current else {
            bail!("the current signing key {current_id} is missing");
        };
        Ok(SigningKeys {
            current,
            current_id: current_id.to_string(),
            all,
        })
    }

    /// Opens the keys the database holds, creating the first one when there is none (once,
    /// however many replicas start together).
    pub async fn open_or_create_in(store: &dyn Store) -> Result<SigningKeys> {
        let (id, seed) = new_key();
        store.add_signing_key(&id, &hex::encode(seed), true).await?;
        let stored = store.signing_keys().await?;
        let current_id = stored
            .iter()
            .find(|k| k.current)
            .map(|k| k.id.clone())
            .unwrap_or_default();
        let seeds = stored
            .into_iter()
            .map(|k| {
                Ok((
                    k.id.clone(),
                    parse_seed(&k.seed_hex)
                        .with_context(|| format!("stored signing key {}", k.id))?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        Self::from_seeds(&current_id, seeds).context("the signing keys in the database")
    }

    /// Creates a new key in the database and makes it current; returns its id.
    pub async fn rotate_in(store: &dyn Store) -> Result<String> {
        let (id, seed) = new_key();
        store
            .add_signing_key(&id, &hex::encode(seed), false)
            .await?;
        Ok(id)
    }

    /// Creates a new key and makes it current; returns its id.
    pub fn rotate(data: &Path) -> Result<String> {
        let dir = dir_of(data);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))?;
        }
        let (id, seed) = new_key();
        write_private(
            &dir.join(format!("{id}.ed25519")),
            format!("{}\n", hex::encode(seed)).as_bytes(),
        )?;
        write_private(&dir.join("current"), format!("{id}\n").as_bytes())?;
        Ok(id)
    }

    pub fn current_id(&self) -> &str {
        &self.current_id
    }

    /// Every key by id, the current one first.
    pub fn public_keys(&self) -> Vec<(String, VerifyingKey)> {
        let mut v = self.all.clone();
        v.sort_by_key(|(id, _)| *id != self.current_id);
        v
    }

    /// Signs `f` with the current key (setting its key id).
    pub fn sign(&self, f: &mut SignedFields) -> [u8; 64] {
        f.key_id = self.current_id.clone();
        signing::sign(&self.current, f)
    }
}
