//! TLS for the Zenoh carrier: mutual TLS on `tls/<address>:<port>` endpoints.
//!
//! Over `tcp/` every frame is authenticated by the envelope's MAC but travels in the clear, and
//! anyone who reaches the endpoint can open a session and fill the receivers' rings. Over `tls/`
//! both sides present a certificate signed by the run's CA and check the other's against it
//! (Zenoh's `enable_mtls`): the link is encrypted, and a host without such a certificate is
//! refused during the handshake, before any Zenoh session exists (docs/transport.md, "TLS").
//!
//! The files are PEM: the CA certificate (the same on every side), this side's certificate
//! (signed by that CA; the trainer's must name the address the robot hosts connect to, as they
//! check the name) and this side's private key, which must be readable by its owner only.

use crate::TransportError;
use std::path::{Path, PathBuf};

/// The TLS files of one side (PEM).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The run's CA certificate: the other side's certificate must be signed by it.
    pub ca: PathBuf,
    /// This side's certificate, signed by the CA. The trainer's names the address (or DNS name)
    /// the robot hosts connect to.
    pub cert: PathBuf,
    /// This side's private key; mode 0600 or stricter (refused if group or others may read it).
    pub key: PathBuf,
}

/// Whether an endpoint is a TLS one (`tls/...`).
pub fn is_tls(locator: &str) -> bool {
    locator.starts_with("tls/")
}

/// Checks that the files are there and readable, and that the key is its owner's only. The
/// error names the file, what is wrong and what is accepted.
pub fn check_files(f: &TlsFiles) -> Result<(), String> {
    for (what, p) in [
        ("CA certificate", &f.ca),
        ("certificate", &f.cert),
        ("private key", &f.key),
    ] {
        std::fs::File::open(p)
            .map_err(|e| format!("TLS {what} {}: {e} (a readable PEM file)", p.display()))?;
    }
    key_is_private(&f.key)
}

#[cfg(unix)]
fn key_is_private(p: &Path) -> Result<(), String> {
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(p)
        .map_err(|e| format!("TLS private key {}: {e}", p.display()))?
        .permissions()
        .mode();
    if mode & 0o077 != 0 {
        return Err(format!(
            "TLS private key {}: mode {:o} lets others read it; accepted: readable by its owner \
             only (chmod 600)",
            p.display(),
            mode & 0o777
        ));
    }
    Ok(())
}

#[cfg(not(unix))]
fn key_is_private(_: &Path) -> Result<(), String> {
    Ok(())
}

/// Zenoh's TLS settings for one side: the listener (`listen`, the trainer) presents its
/// certificate as a server, a robot host as a client; both require the other's certificate
/// (mutual TLS) and robot hosts check that the trainer's names the address they connect to.
pub(crate) fn apply(
    c: &mut ::zenoh::Config,
    f: &TlsFiles,
    listen: bool,
) -> Result<(), TransportError> {
    check_files(f).map_err(TransportError::Setup)?;
    let path = |p: &Path| -> Result<String, TransportError> {
        let s = p.to_str().ok_or_else(|| {
            TransportError::Setup(format!("TLS file {}: not a UTF-8 path", p.display()))
        })?;
        if s.chars().any(char::is_control) {
            return Err(TransportError::Setup(format!(
                "TLS file {s:?}: control characters in the path"
            )));
        }
        Ok(crate::zenoh::json_string(s))
    };
    let mut set = |k: &str, v: String| {
        c.insert_json5(&format!("transport/link/tls/{k}"), &v)
            .map_err(|e| TransportError::Setup(format!("zenoh config tls/{k} = {v}: {e}")))
    };
    set("root_ca_certificate", path(&f.ca)?)?;
    set("enable_mtls", "true".into())?;
    if listen {
        set("listen_certificate", path(&f.cert)?)?;
        set("listen_private_key", path(&f.key)?)?;
    } else {
        set("connect_certificate", path(&f.cert)?)?;
        set("connect_private_key", path(&f.key)?)?;
        set("verify_name_on_connect", "true".into())?;
    }
    Ok(())
}
