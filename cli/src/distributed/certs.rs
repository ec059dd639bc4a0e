//! `resync certs --out DIR --dgs dg1,dg2,…`: a lab CA and one certificate and key per agent,
//! for the agents' mutual TLS (`resync_mesh::certs`: the files, their modes, why the CA's key
//! is not kept; `docs/distributed.md`, "Security"). Keys are never printed or logged; an
//! existing set is refused unless `--force`.

use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct CertsArgs {
    /// Directory for the set (created, mode 0700, if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The agents' DG names, comma-separated (`dg1,dg2,dg3,dg4`): each gets a certificate
    /// with that common name.
    #[arg(long, value_delimiter = ',', required = true)]
    pub dgs: Vec<String>,
    /// Validity of the certificates, days from now.
    #[arg(long, default_value_t = 365, value_parser = clap::value_parser!(u32).range(1..=3650))]
    pub days: u32,
    /// Replace an existing set in DIR (otherwise existing files are refused).
    #[arg(long)]
    pub force: bool,
}

/// `resync certs`.
pub fn run(a: &CertsArgs) -> anyhow::Result<crate::exit::Status> {
    let set = resync_mesh::certs::make(&a.out, &a.dgs, a.days, a.force)?;
    outln!(
        "wrote {} and a certificate and key for each of {} in {} (keys mode 0600; the CA's key is not kept)",
        set.ca.display(),
        a.dgs.join(", "),
        a.out.display()
    )?;
    Ok(crate::exit::Status::Ok)
}
