//! The kernel's floor under the Zenoh figures: the same number of bytes as a transition envelope
//! bounced over a plain loopback TCP connection between the same two kinds of process
//! (`std::net`, `TCP_NODELAY` on both ends, blocking reads, one `write` per message, a 2-byte
//! length prefix), no encoding and no Zenoh. Zenoh over `tcp/127.0.0.1` can go no lower than
//! this on the machine that runs it: `p50_ns_tcp`.

use crate::spawn_child;
use anyhow::{bail, Context};
use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};
use transport::process::ChildGuard;

use crate::{PrefixedBuf as Buf, LEN_PREFIX as PREFIX};

/// Round trips of `frame_len` bytes to a `tcp-bounce` process.
pub(crate) struct TcpLink {
    s: TcpStream,
    child: ChildGuard,
    out: Buf,
    inbuf: Buf,
    frame_len: usize,
}

impl TcpLink {
    pub(crate) fn open(frame_len: usize) -> anyhow::Result<Self> {
        if frame_len > shared::MAX_FRAME {
            bail!(
                "a TCP bounce of {frame_len} bytes: at most {} are accepted",
                shared::MAX_FRAME
            );
        }
        let listener =
            TcpListener::bind("127.0.0.1:0").context("binding the benchmark's TCP socket")?;
        let addr = listener.local_addr()?.to_string();
        let child = spawn_child("tcp-bounce", &addr)?;
        let (s, _) = listener
            .accept()
            .context("accepting the TCP bounce process")?;
        s.set_nodelay(true)?;
        s.set_read_timeout(Some(Duration::from_secs(5)))?;
        let mut out = [0u8; PREFIX + shared::MAX_FRAME];
        out[..PREFIX].copy_from_slice(&(frame_len as u16).to_le_bytes());
        for (i, b) in out[PREFIX..PREFIX + frame_len].iter_mut().enumerate() {
            *b = i as u8;
        }
        Ok(TcpLink {
            s,
            child,
            out,
            inbuf: [0; PREFIX + shared::MAX_FRAME],
            frame_len,
        })
    }

    pub(crate) fn round_trip(&mut self) -> anyhow::Result<u64> {
        let n = self.frame_len;
        let start = Instant::now();
        self.s.write_all(&self.out[..PREFIX + n])?;
        let k = crate::recv_prefixed(&mut self.s, &mut self.inbuf)?;
        let end = Instant::now();
        if k != n {
            bail!("bounced TCP message came back with {k} bytes instead of {n}");
        }
        Ok(end.duration_since(start).as_nanos() as u64)
    }

    pub(crate) fn close(mut self) -> anyhow::Result<()> {
        self.s.write_all(&0u16.to_le_bytes())?;
        let _ = self.child.wait();
        Ok(())
    }
}

/// Child mode `tcp-bounce ADDRESS`: sends every message back as it came, until an empty one.
pub(crate) fn child_bounce(addr: &str) -> anyhow::Result<()> {
    let mut s = TcpStream::connect(addr).with_context(|| format!("connecting to {addr}"))?;
    s.set_nodelay(true)?;
    s.set_read_timeout(Some(Duration::from_secs(30)))?;
    let mut buf: Buf = [0; PREFIX + shared::MAX_FRAME];
    loop {
        let n = crate::recv_prefixed(&mut s, &mut buf)?;
        if n == 0 {
            return Ok(());
        }
        s.write_all(&buf[..PREFIX + n])?;
    }
}
