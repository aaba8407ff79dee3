//! `recal keys create|list|revoke`: API keys straight in the calibration database, for the
//! operator at the machine (the running service finds a key created here on first use, and
//! refuses one revoked here within a second: the database's change feed).

use crate::service::config::StoreLocation;
use anyhow::{Context, Result};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct KeysArgs {
    #[command(subcommand)]
    action: Action,
    #[command(flatten)]
    at: StoreLocation,
}

#[derive(clap::Subcommand, Debug)]
enum Action {
    /// Create a key and print its token (shown once).
    Create {
        /// admin, maintenance, viewer or unit.
        #[arg(long)]
        role: String,
        /// The serial a unit key is bound to (required for, and only for, --role unit).
        #[arg(long)]
        unit: Option<String>,
        /// Whose key (recorded in the audit trail); default: the role (or the unit serial).
        #[arg(long)]
        name: Option<String>,
    },
    /// List keys (never their tokens).
    List,
    /// Revoke a key by id.
    Revoke { id: String },
    /// Make a new Ed25519 key sign compensation sets (older keys stay listed; restart the
    /// service to use it).
    RotateSigningKey,
}

pub fn run(a: KeysArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(keys(a))
}

async fn keys(a: KeysArgs) -> Result<ExitCode> {
    use crate::service::compensation::signing_keys::SigningKeys;
    std::fs::create_dir_all(&a.at.data)
        .with_context(|| format!("cannot create {}", a.at.data.display()))?;
    let store = crate::store::open(&a.at.database_url())
        .await
        .context("opening the database")?;
    if let Action::RotateSigningKey = a.action {
        // Where the deployment keeps them: the database's table, or the data directory.
        let id = if store.holds_signing_keys() {
            SigningKeys::rotate_in(&*store).await?
        } else {
            SigningKeys::rotate(&a.at.data)?
        };
        println!("signing key {id} is now current (signing from each process's next start)");
        return Ok(ExitCode::SUCCESS);
    }
    let by = format!(
        "{} (recal keys)",
        std::env::var("USER").unwrap_or_else(|_| "operator".into())
    );
    match a.action {
        Action::Create { role, unit, name } => {
            let name = name
                .or_else(|| unit.clone())
                .unwrap_or_else(|| role.clone());
            let (token, key) =
                crate::service::api::keys::make_key(&*store, &role, unit, &name, &by)
                    .await
                    .map_err(|e| anyhow::anyhow!("{}", e.problem.detail))?;
            store.create_key(&key).await?;
            eprintln!(
                "created key {} ({}{}) for {}; the token is shown once:",
                key.id,
                key.role,
                key.unit_serial
                    .as_deref()
                    .map(|s| format!(" of {s}"))
                    .unwrap_or_default(),
                key.name
            );
            println!("{token}");
        }
        Action::List => {
            println!("id\ttoken_prefix\trole\tunit_serial\tname\tcreated_at\trevoked_at");
            for k in store.list_keys().await? {
                println!(
                    "{}\t{}…\t{}\t{}\t{}\t{}\t{}",
                    k.id,
                    k.token_prefix,
                    k.role,
                    k.unit_serial.as_deref().unwrap_or("-"),
                    k.name,
                    k.created_at,
                    k.revoked_at
                        .map_or_else(|| "-".to_string(), |t| t.to_string())
                );
            }
        }
        Action::Revoke { id } => {
            let k = store.revoke_key(&id, &by).await?;
            println!("revoked {} ({} of {})", k.id, k.role, k.name);
        }
        Action::RotateSigningKey => {}
    }
    Ok(ExitCode::SUCCESS)
}
