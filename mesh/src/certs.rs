//! A lab CA and one certificate and key per agent, for the agents' mutual TLS
//! (`resync certs`; `resync sil --distributed` makes a throw-away set for each run).
//!
//! Files: `DIR/ca.pem` (the CA's certificate, 0644), `DIR/<dg>.pem` (the agent's certificate:
//! common name and DNS name the DG's name, issued by the CA (named `resync lab CA <time of
//! making, ns>`, so two sets' CAs differ), for server and client use, 0644),
//! `DIR/<dg>.key` (its ECDSA P-256 private key, PKCS#8 PEM, created 0600; `DIR` itself is
//! created 0700). The CA's own key is never written: it exists in memory while the set is
//! made, so no file on the lab's machines can issue another agent's certificate; to add an
//! agent, make a new set. Keys are never printed or logged. Existing files are not
//! overwritten unless `force` (which replaces the whole set).

use crate::error::MeshError;
use crate::keys::check_chunk;
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};
use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use time::{Duration, OffsetDateTime};

/// The CA certificate's file name in a set.
pub const CA_FILE: &str = "ca.pem";

/// The files of a set.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CertSet {
    /// The CA's certificate.
    pub ca: PathBuf,
    /// Per DG: its certificate and its key.
    pub agents: BTreeMap<String, (PathBuf, PathBuf)>,
}

/// Makes a set for `dgs` in `dir`, valid `days` days from now (module doc). Refuses a name
/// that is not one key chunk, a repeated one, `ca`, and existing files unless `force`.
pub fn make(dir: &Path, dgs: &[String], days: u32, force: bool) -> Result<CertSet, MeshError> {
    for (i, dg) in dgs.iter().enumerate() {
        check_chunk("dgs", dg)?;
        if dg == "ca" || dgs[..i].contains(dg) {
            return Err(fail(format!(
                "dgs: `{dg}` given twice, or named like the CA's file"
            )));
        }
    }
    if dgs.is_empty() {
        return Err(fail("dgs: no DG named".into()));
    }
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(|e| fail(format!("cannot create {}: {e}", dir.display())))?;
    let set = CertSet {
        ca: dir.join(CA_FILE),
        agents: dgs
            .iter()
            .map(|dg| {
                let f = (dir.join(format!("{dg}.pem")), dir.join(format!("{dg}.key")));
                (dg.clone(), f)
            })
            .collect(),
    };
    let files = std::iter::once(&set.ca).chain(set.agents.values().flat_map(|(c, k)| [c, k]));
    for f in files {
        if f.exists() {
            if !force {
                return Err(fail(format!(
                    "{} exists: refusing to overwrite a certificate or key (`--force` replaces the whole set)",
                    f.display()
                )));
            }
            std::fs::remove_file(f)
                .map_err(|e| fail(format!("cannot remove {}: {e}", f.display())))?;
        }
    }
    let now = OffsetDateTime::now_utc();
    let until = now + Duration::days(i64::from(days));
    let ca_key = KeyPair::generate().map_err(|e| fail(format!("the CA's key: {e}")))?;
    let mut ca =
        CertificateParams::new(Vec::<String>::new()).map_err(|e| fail(format!("the CA: {e}")))?;
    // A name of its own per CA, so another set's certificates are told apart by issuer.
    ca.distinguished_name = name(&format!("resync lab CA {}", now.unix_timestamp_nanos()));
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    (ca.not_before, ca.not_after) = (now - Duration::minutes(5), until);
    let ca_cert = ca
        .self_signed(&ca_key)
        .map_err(|e| fail(format!("signing the CA: {e}")))?;
    write_new(&set.ca, ca_cert.pem().as_bytes(), 0o644)?;
    for (dg, (cert_path, key_path)) in &set.agents {
        let key = KeyPair::generate().map_err(|e| fail(format!("{dg}'s key: {e}")))?;
        let mut p = CertificateParams::new(vec![dg.clone()])
            .map_err(|e| fail(format!("{dg}'s certificate: {e}")))?;
        p.distinguished_name = name(dg);
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        (p.not_before, p.not_after) = (now - Duration::minutes(5), until);
        let cert = p
            .signed_by(&key, &ca_cert, &ca_key)
            .map_err(|e| fail(format!("signing {dg}'s certificate: {e}")))?;
        write_new(key_path, key.serialize_pem().as_bytes(), 0o600)?;
        write_new(cert_path, cert.pem().as_bytes(), 0o644)?;
    }
    Ok(set)
}

/// A distinguished name of its common name alone.
fn name(cn: &str) -> DistinguishedName {
    let mut d = DistinguishedName::new();
    d.push(DnType::CommonName, cn);
    d
}

/// Writes `bytes` to a new file `path` created with `mode` (never an existing one: the mode
/// of a file opened for truncation would be kept).
fn write_new(path: &Path, bytes: &[u8], mode: u32) -> Result<(), MeshError> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .map_err(|e| fail(format!("cannot write {}: {e}", path.display())))
}

fn fail(why: String) -> MeshError {
    MeshError::Certs(why)
}

impl CertSet {
    /// Agent `dg`'s TLS files in this set.
    pub fn tls(&self, dg: &str) -> Option<crate::TlsFiles> {
        self.agents.get(dg).map(|(cert, key)| crate::TlsFiles {
            ca: self.ca.clone(),
            cert: cert.clone(),
            key: key.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_set_with_private_keys_and_no_overwrite() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("certs");
        let dgs = vec!["dg1".to_owned(), "dg2".to_owned()];
        let set = make(&d, &dgs, 2, false).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&d), 0o700);
        let (c2, k2) = &set.agents["dg2"];
        assert_eq!(mode(k2), 0o600);
        assert_eq!(mode(c2) & 0o600, 0o600);
        let key = std::fs::read_to_string(k2).unwrap();
        assert!(key.starts_with("-----BEGIN PRIVATE KEY-----"), "PKCS#8");
        let pem = std::fs::read_to_string(c2).unwrap();
        let der = der_of(&pem);
        // The DG's name is in the certificate (subject CN and SAN): the ACL reads the CN.
        assert!(der.windows(3).filter(|w| *w == b"dg2").count() >= 2);
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            5,
            "no CA key written"
        );
        let e = make(&d, &dgs, 2, false).unwrap_err().to_string();
        assert!(e.contains("exists") && e.contains("--force"), "{e}");
        assert_eq!(std::fs::read_to_string(k2).unwrap(), key, "untouched");
        make(&d, &dgs, 2, true).unwrap();
        assert_ne!(std::fs::read_to_string(k2).unwrap(), key, "replaced");
        assert_eq!(mode(k2), 0o600);
        let bads: [&[&str]; 4] = [&["dg/1"], &["dg1", "dg1"], &["ca"], &[]];
        for bad in bads {
            let v: Vec<String> = bad.iter().map(|s| s.to_string()).collect();
            assert!(make(&d, &v, 1, true).is_err(), "{bad:?}");
        }
    }

    /// The DER bytes of a one-certificate PEM.
    fn der_of(pem: &str) -> Vec<u8> {
        let b64: String = pem.lines().filter(|l| !l.starts_with("-----")).collect();
        base64_decode(&b64)
    }

    fn base64_decode(s: &str) -> Vec<u8> {
        let val = |c: u8| match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            _ => 63,
        };
        let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').map(val).collect();
        bytes
            .chunks(4)
            .flat_map(|c| {
                let n = c
                    .iter()
                    .enumerate()
                    .fold(0u32, |n, (i, &v)| n | u32::from(v) << (18 - 6 * i));
                let out = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
                out[..c.len() - 1].to_vec()
            })
            .collect()
    }
}
