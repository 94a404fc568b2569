//! Zenoh over mutual TLS on 127.0.0.1 (`tls/` endpoints, `transport::zenoh_tls`): the test makes
//! its own CA and certificates (rcgen). Two robot hosts with certificates of the run's CA exchange
//! frames with the trainer; a host whose certificate another CA signed is refused (it never sees
//! the trainer, the trainer never sees it), and so is a trainer whose certificate names another
//! address; wrong settings are refused with what is accepted.

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
};
use std::path::Path;
use std::time::{Duration, Instant};
use transport::iox2::Side;
use transport::zenoh::{open_side, Endpoint, TlsFiles, ZenohConfig, ZenohRx};
use transport::{FrameRx, FrameTx};

struct Ca {
    issuer: Issuer<'static, KeyPair>,
    pem: String,
}

fn ca(name: &str) -> Ca {
    let key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.distinguished_name.push(DnType::CommonName, name);
    let pem = p.self_signed(&key).unwrap().pem();
    Ca {
        issuer: Issuer::new(p, key),
        pem,
    }
}

fn write(p: &Path, text: &str, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(p, text).unwrap();
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// A certificate for `names` signed by `signer`, with `trust` as the CA it checks its peer with.
fn files(dir: &Path, stem: &str, names: &[&str], signer: &Ca, trust: &Ca) -> TlsFiles {
    let key = KeyPair::generate().unwrap();
    let mut p =
        CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    p.distinguished_name.push(DnType::CommonName, stem);
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    let cert = p.signed_by(&key, &signer.issuer).unwrap();
    let f = TlsFiles {
        ca: dir.join(format!("{stem}-ca.pem")),
        cert: dir.join(format!("{stem}.pem")),
        key: dir.join(format!("{stem}.key")),
    };
    write(&f.ca, &trust.pem, 0o644);
    write(&f.cert, &cert.pem(), 0o644);
    write(&f.key, &key.serialize_pem(), 0o600);
    f
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn run_id(tag: &str) -> String {
    format!("tls{}-{tag}", std::process::id())
}

fn side(
    id: &str,
    side: Side,
    ep: Endpoint,
    host: &str,
    tls: &TlsFiles,
) -> (transport::zenoh::ZenohTx, ZenohRx) {
    open_side(id, side, &ZenohConfig::new(ep, host).with_tls(tls.clone())).unwrap()
}

/// Drains `rx` until `want` frames came (or 20 s): (key expression, bytes) of each.
fn drain(rx: &mut ZenohRx, want: usize) -> Vec<(String, Vec<u8>)> {
    drain_for(rx, want, Duration::from_secs(20))
}

/// As [`drain`], for at most `limit`.
fn drain_for(rx: &mut ZenohRx, want: usize, limit: Duration) -> Vec<(String, Vec<u8>)> {
    let mut got = Vec::new();
    let t = Instant::now();
    while got.len() < want && t.elapsed() < limit {
        rx.drain_keyed(&mut |k, f| got.push((k.to_string(), f.to_vec())))
            .unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    got
}

#[test]
fn two_robot_hosts_exchange_frames_with_the_trainer_over_mutual_tls() {
    let dir = tempfile_dir("ok");
    let run_ca = ca("run CA");
    let trainer_files = files(&dir, "trainer", &["127.0.0.1"], &run_ca, &run_ca);
    let id = run_id("ok");
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let (mut ttx, mut trx) = side(
        &id,
        Side::Trainer,
        Endpoint::Listen(ep.clone()),
        "trainer",
        &trainer_files,
    );
    let mut hosts: Vec<_> = ["h0", "h1"]
        .iter()
        .map(|h| {
            let f = files(&dir, h, &[h], &run_ca, &run_ca);
            let s = side(&id, Side::Sim, Endpoint::Connect(ep.clone()), h, &f);
            s.0.wait_for_peer(Duration::from_secs(20))
                .unwrap_or_else(|e| panic!("{h} did not reach the trainer over TLS: {e}"));
            s
        })
        .collect();
    let t = Instant::now();
    while trx.hosts_alive().len() < 2 && t.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(trx.hosts_alive(), vec!["h0".to_string(), "h1".to_string()]);
    ttx.wait_for_peer(Duration::from_secs(20)).unwrap();
    // Up: each host's frame arrives under its own key; down: every host gets the trainer's.
    hosts[0].0.send(b"from h0").unwrap();
    hosts[1].0.send_batch(&[b"h1 a", b"h1 b"]).unwrap();
    let mut up = drain(&mut trx, 3);
    up.sort();
    let keys: Vec<(&str, &[u8])> = up
        .iter()
        .map(|(k, f)| (transport::zenoh::host_of(k).unwrap(), f.as_slice()))
        .collect();
    assert_eq!(
        keys,
        vec![
            ("h0", &b"from h0"[..]),
            ("h1", &b"h1 a"[..]),
            ("h1", &b"h1 b"[..])
        ]
    );
    ttx.send(b"policy").unwrap();
    for (_, rx) in &mut hosts {
        let got = drain(rx, 1);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].1, b"policy");
    }
    assert_eq!(
        trx.counts(),
        transport::RxCounts::default(),
        "nothing lost or refused"
    );
}

#[test]
fn a_host_whose_certificate_another_ca_signed_is_refused() {
    let dir = tempfile_dir("refused");
    let run_ca = ca("run CA");
    let other_ca = ca("another CA");
    let trainer_files = files(&dir, "trainer", &["127.0.0.1"], &run_ca, &run_ca);
    let id = run_id("refused");
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let (_ttx, mut trx) = side(
        &id,
        Side::Trainer,
        Endpoint::Listen(ep.clone()),
        "trainer",
        &trainer_files,
    );
    // It trusts the run's CA (so it would accept the trainer), but its own certificate is not
    // the run CA's: the trainer refuses it in the handshake.
    let intruder = files(&dir, "intruder", &["intruder"], &other_ca, &run_ca);
    assert!(
        !reaches(&id, &ep, "intruder", &intruder),
        "a certificate of another CA got a session"
    );
    assert!(
        drain_for(&mut trx, 1, Duration::from_millis(500)).is_empty(),
        "nothing of it reached the trainer"
    );
    assert!(trx.hosts_alive().is_empty());

    // A trainer whose certificate names another address: the robot host refuses it.
    let id2 = run_id("name");
    let ep2 = format!("tls/127.0.0.1:{}", free_port());
    let elsewhere = files(&dir, "elsewhere", &["10.9.9.9"], &run_ca, &run_ca);
    let (_t2, trx2) = side(
        &id2,
        Side::Trainer,
        Endpoint::Listen(ep2.clone()),
        "trainer",
        &elsewhere,
    );
    let host = files(&dir, "h0", &["h0"], &run_ca, &run_ca);
    assert!(
        !reaches(&id2, &ep2, "h0", &host),
        "a trainer certificate for another address was accepted"
    );
    assert!(trx2.hosts_alive().is_empty());
}

/// Whether a robot host with `tls` reaches the trainer on `ep` within 3 s, sending a frame once
/// it does (its session is opened on a thread: a refused client may keep retrying inside the open).
fn reaches(id: &str, ep: &str, host: &str, tls: &TlsFiles) -> bool {
    let (tell, told) = std::sync::mpsc::channel();
    let (id, ep, host, tls) = (
        id.to_string(),
        ep.to_string(),
        host.to_string(),
        tls.clone(),
    );
    std::thread::spawn(move || {
        let cfg = ZenohConfig::new(Endpoint::Connect(ep), &host).with_tls(tls);
        let ok = match open_side(&id, Side::Sim, &cfg) {
            Ok((mut tx, _rx)) => {
                let ok = tx.wait_for_peer(Duration::from_secs(3)).is_ok();
                let _ = tx.send(b"forged");
                ok
            }
            Err(_) => false,
        };
        let _ = tell.send(ok);
    });
    told.recv_timeout(Duration::from_millis(4500))
        .unwrap_or(false)
}

#[test]
fn tls_settings_that_cannot_work_are_refused_with_what_is_accepted() {
    let dir = tempfile_dir("settings");
    let run_ca = ca("run CA");
    let f = files(&dir, "trainer", &["127.0.0.1"], &run_ca, &run_ca);
    let err = |ep: &str, tls: Option<&TlsFiles>| {
        let mut c = ZenohConfig::new(Endpoint::Listen(ep.to_string()), "trainer");
        c.tls = tls.cloned();
        match open_side(&run_id("settings"), Side::Trainer, &c) {
            Ok(_) => panic!("{ep} with {tls:?} was accepted"),
            Err(e) => e.to_string(),
        }
    };
    let port = free_port();
    let e = err(&format!("tls/127.0.0.1:{port}"), None);
    assert!(e.contains("needs the TLS files"), "{e}");
    let e = err(&format!("tcp/127.0.0.1:{port}"), Some(&f));
    assert!(e.contains("use tls/<address>:<port>"), "{e}");
    let missing = TlsFiles {
        cert: dir.join("nowhere.pem"),
        ..f.clone()
    };
    let e = err(&format!("tls/127.0.0.1:{port}"), Some(&missing));
    assert!(
        e.contains("nowhere.pem") && e.contains("readable PEM file"),
        "{e}"
    );
    write(&f.key, &std::fs::read_to_string(&f.key).unwrap(), 0o644);
    let e = err(&format!("tls/127.0.0.1:{port}"), Some(&f));
    assert!(e.contains("mode 644") && e.contains("chmod 600"), "{e}");
    assert!(transport::zenoh::check_endpoint("tls/0.0.0.0:7447").is_ok());
    let e = transport::zenoh::check_endpoint("quic/0.0.0.0:7447").unwrap_err();
    assert!(e.contains("tls/<address>:<port>"), "{e}");
}

/// A fresh directory for one test's files (removed first if a killed run left it).
fn tempfile_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("zenoh-tls-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
