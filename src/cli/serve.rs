//! `recal serve`: the fleet service (see `service`); `recal openapi`: print the generated
//! OpenAPI document (regenerate the committed one with `recal openapi > openapi/openapi.json`).

use crate::service::config::ServeConfig;
use anyhow::Result;
use std::process::ExitCode;

pub fn run(config: ServeConfig) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(crate::service::serve(config))?;
    Ok(ExitCode::SUCCESS)
}

pub fn openapi() -> Result<ExitCode> {
    print!("{}", crate::service::app::openapi_document()?);
    Ok(ExitCode::SUCCESS)
}
