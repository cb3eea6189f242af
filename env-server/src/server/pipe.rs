//! The owner's pipe: the embedding client's own session over two inherited pipes.
//!
//! The messages are the protocol's MessagePack maps, each framed by its length as a
//! 4-byte little-endian integer. Why a pipe beside the ROUTER socket: libzmq moves every
//! message through an I/O thread on each side, so one round trip wakes six threads in
//! turn; over a pipe it wakes two. With both ends pinned to one CPU that is the
//! difference between about 50 µs and about 7 µs a round trip on this VM
//! (docs/benchmarks.md). The pipe carries one session, the client that started the
//! server; everyone else still connects over ZeroMQ.

use std::collections::VecDeque;

/// The identity of the pipe's session. ROUTER identities libzmq generates are 5 bytes
/// and a peer's own identity may not start with a zero byte, so no ZeroMQ peer can
/// have this one.
pub const PIPE_IDENTITY: &[u8] = b"\0owner-pipe";

/// Bytes of the length prefix.
const HEADER: usize = 4;

/// One thing read from the pipe.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    /// A whole message.
    Frame(Vec<u8>),
    /// A message longer than the limit, of this many bytes: skipped, never buffered.
    Oversized(u64),
}

/// Splits a byte stream into length-prefixed frames, skipping oversized ones without
/// holding them, so that no length a peer announces makes the server allocate it.
#[derive(Debug)]
pub struct Framer {
    max: usize,
    buf: Vec<u8>,
    skip: u64,
}

impl Framer {
    /// A framer accepting messages of at most `max` bytes.
    pub fn new(max: usize) -> Self {
        Self { max, buf: Vec::new(), skip: 0 }
    }

    /// Feeds received bytes; returns the frames they complete, in order.
    pub fn push(&mut self, mut bytes: &[u8]) -> Vec<Incoming> {
        let mut out = Vec::new();
        loop {
            if self.skip > 0 {
                let n = (self.skip.min(bytes.len() as u64)) as usize;
                self.skip -= n as u64;
                bytes = &bytes[n..];
                if self.skip > 0 {
                    return out;
                }
            }
            // Whole frames straight from the input, without copying them into `buf`.
            if self.buf.is_empty() {
                while bytes.len() >= HEADER {
                    let len = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as usize;
                    if len > self.max {
                        break;
                    }
                    if bytes.len() < HEADER + len {
                        break;
                    }
                    out.push(Incoming::Frame(bytes[HEADER..HEADER + len].to_vec()));
                    bytes = &bytes[HEADER + len..];
                }
            }
            if bytes.is_empty() {
                return out;
            }
            // A partial header or frame: gather it in `buf`.
            let need_header = HEADER.saturating_sub(self.buf.len());
            if need_header > 0 {
                let n = need_header.min(bytes.len());
                self.buf.extend_from_slice(&bytes[..n]);
                bytes = &bytes[n..];
                if self.buf.len() < HEADER {
                    return out;
                }
            }
            let len = u32::from_le_bytes([self.buf[0], self.buf[1], self.buf[2], self.buf[3]]) as usize;
            if len > self.max {
                out.push(Incoming::Oversized(len as u64));
                self.buf.clear();
                self.skip = len as u64;
                continue;
            }
            let have = self.buf.len() - HEADER;
            let n = (len - have).min(bytes.len());
            self.buf.extend_from_slice(&bytes[..n]);
            bytes = &bytes[n..];
            if self.buf.len() == HEADER + len {
                out.push(Incoming::Frame(self.buf[HEADER..].to_vec()));
                self.buf.clear();
                continue;
            }
            return out;
        }
    }
}

/// Frames `payload` for the pipe.
pub fn frame(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// The server's end of the owner's pipes: non-blocking, so that an owner that stops
/// reading or writing never stalls the other sessions.
#[derive(Debug)]
pub struct OwnerPipe {
    rx: std::fs::File,
    tx: std::fs::File,
    framer: Framer,
    /// Read buffer, kept: zeroing 64 KiB per read would cost more than the read.
    chunk: Vec<u8>,
    out: VecDeque<u8>,
    max_out: usize,
    closed: bool,
}

#[cfg(unix)]
fn set_nonblocking(fd: i32, what: &str) -> std::io::Result<()> {
    // SAFETY: fcntl on a descriptor number only reads and sets its flags; an invalid
    // number is reported as EBADF, which becomes the error.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 {
        let e = std::io::Error::last_os_error();
        return Err(std::io::Error::new(e.kind(), format!("{what} descriptor {fd}: {e}")));
    }
    // SAFETY: as above.
    if unsafe { libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) } < 0 {
        let e = std::io::Error::last_os_error();
        return Err(std::io::Error::new(e.kind(), format!("{what} descriptor {fd}: {e}")));
    }
    Ok(())
}

impl OwnerPipe {
    /// Takes over inherited descriptors: `read_fd` carries requests in, `write_fd`
    /// replies out. Messages over `max_message` bytes are refused; replies the owner
    /// has not read beyond `max_unread` bytes are dropped, as a ROUTER socket drops
    /// them past its high-water mark.
    #[cfg(unix)]
    pub fn from_fds(read_fd: i32, write_fd: i32, max_message: usize, max_unread: usize) -> std::io::Result<Self> {
        use std::os::fd::FromRawFd;
        if read_fd == write_fd || read_fd < 0 || write_fd < 0 {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("need two distinct descriptors, got {read_fd} and {write_fd}")));
        }
        set_nonblocking(read_fd, "request")?;
        set_nonblocking(write_fd, "reply")?;
        // SAFETY: both descriptors were just checked to be open, are distinct, and are
        // handed to this process by its parent for the server alone: from here the
        // files own them.
        let (rx, tx) = unsafe { (std::fs::File::from_raw_fd(read_fd), std::fs::File::from_raw_fd(write_fd)) };
        Ok(Self { rx, tx, framer: Framer::new(max_message), chunk: vec![0; 64 * 1024], out: VecDeque::new(), max_out: max_unread, closed: false })
    }

    /// Pipes are a Unix facility.
    #[cfg(not(unix))]
    pub fn from_fds(_read_fd: i32, _write_fd: i32, _max_message: usize, _max_unread: usize) -> std::io::Result<Self> {
        Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "the owner's pipe needs a Unix system"))
    }

    /// The descriptor requests arrive on (poll it for reading).
    #[cfg(unix)]
    pub fn read_fd(&self) -> i32 {
        use std::os::fd::AsRawFd;
        self.rx.as_raw_fd()
    }

    /// The descriptor replies leave by (poll it for writing while [`Self::wants_write`]).
    #[cfg(unix)]
    pub fn write_fd(&self) -> i32 {
        use std::os::fd::AsRawFd;
        self.tx.as_raw_fd()
    }

    /// True once the owner closed its end (or the pipe failed): the session is over.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// True while replies wait for room in the pipe.
    pub fn wants_write(&self) -> bool {
        !self.out.is_empty() && !self.closed
    }

    /// Reads what is there without blocking, at most `budget` bytes (so that a flood
    /// cannot keep the I/O thread from the other sessions), and returns the messages.
    pub fn read(&mut self, budget: usize) -> Vec<Incoming> {
        use std::io::Read;
        let mut out = Vec::new();
        let mut taken = 0;
        while taken < budget && !self.closed {
            match self.rx.read(&mut self.chunk) {
                Ok(0) => self.closed = true,
                Ok(n) => {
                    taken += n;
                    out.extend(self.framer.push(&self.chunk[..n]));
                    if n < self.chunk.len() {
                        // A short read emptied the pipe; what comes later wakes the poll.
                        break;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => self.closed = true,
            }
        }
        out
    }

    /// Queues one reply and writes what the pipe takes now.
    pub fn send(&mut self, payload: &[u8]) {
        if self.closed || self.out.len() + HEADER + payload.len() > self.max_out {
            return;
        }
        self.out.extend((payload.len() as u32).to_le_bytes());
        self.out.extend(payload);
        self.flush();
    }

    /// Writes queued replies until the pipe is full.
    pub fn flush(&mut self) {
        use std::io::Write;
        while !self.out.is_empty() && !self.closed {
            let (a, _) = self.out.as_slices();
            match self.tx.write(a) {
                Ok(0) => self.closed = true,
                Ok(n) => {
                    self.out.drain(..n);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(_) => self.closed = true,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(v: Vec<Incoming>) -> Vec<Vec<u8>> {
        v.into_iter()
            .map(|i| match i {
                Incoming::Frame(f) => f,
                Incoming::Oversized(n) => format!("oversized {n}").into_bytes(),
            })
            .collect()
    }

    #[test]
    fn frames_split_anywhere_come_out_whole_and_in_order() {
        let msgs: Vec<Vec<u8>> = vec![b"a".to_vec(), vec![], b"hello world".to_vec(), vec![7; 300]];
        let stream: Vec<u8> = msgs.iter().flat_map(|m| frame(m)).collect();
        for cut in 1..stream.len() {
            let mut f = Framer::new(1000);
            let mut got = frames(f.push(&stream[..cut]));
            got.extend(frames(f.push(&stream[cut..])));
            assert_eq!(got, msgs, "cut at {cut}");
        }
        let mut f = Framer::new(1000);
        let got: Vec<Vec<u8>> = stream.iter().flat_map(|b| frames(f.push(&[*b]))).collect();
        assert_eq!(got, msgs, "byte by byte");
    }

    #[test]
    fn an_oversized_frame_is_reported_skipped_and_the_stream_goes_on() {
        let mut stream = frame(&[1u8; 50]);
        stream.extend(frame(b"ok"));
        // A header claiming 4 GiB − 1 with no body: nothing is allocated for it.
        let mut huge = stream.clone();
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut f = Framer::new(10);
        assert_eq!(frames(f.push(&stream)), vec![b"oversized 50".to_vec(), b"ok".to_vec()]);
        for cut in 1..stream.len() {
            let mut f = Framer::new(10);
            let mut got = frames(f.push(&stream[..cut]));
            got.extend(frames(f.push(&stream[cut..])));
            assert_eq!(got, vec![b"oversized 50".to_vec(), b"ok".to_vec()], "cut at {cut}");
        }
        let mut f = Framer::new(10);
        assert_eq!(frames(f.push(&huge)), vec![b"oversized 50".to_vec(), b"ok".to_vec(), format!("oversized {}", u32::MAX).into_bytes()]);
        assert!(f.buf.capacity() < 1000);
    }

    #[cfg(unix)]
    #[test]
    fn a_pipe_round_trip_and_the_owner_closing() {
        use std::io::{Read, Write};
        use std::os::fd::{AsRawFd, FromRawFd};
        let mut fds = [0i32; 2];
        // SAFETY: pipe writes two fresh descriptors into the array.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let (req_r, req_w) = (fds[0], fds[1]);
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        let (rep_r, rep_w) = (fds[0], fds[1]);
        // SAFETY: the descriptors are fresh and owned here.
        let (mut client_w, mut client_r) = unsafe { (std::fs::File::from_raw_fd(req_w), std::fs::File::from_raw_fd(rep_r)) };
        let mut p = OwnerPipe::from_fds(req_r, rep_w, 1 << 20, 1 << 20).unwrap();
        assert!(p.read(1 << 20).is_empty(), "nothing there yet, and no blocking");
        client_w.write_all(&frame(b"ping")).unwrap();
        assert_eq!(frames(p.read(1 << 20)), vec![b"ping".to_vec()]);
        p.send(b"pong");
        let mut got = [0u8; 8];
        client_r.read_exact(&mut got).unwrap();
        assert_eq!(&got, &frame(b"pong")[..]);
        assert!(!p.is_closed());
        drop(client_w);
        assert!(p.read(1 << 20).is_empty());
        assert!(p.is_closed());
        assert!(OwnerPipe::from_fds(client_r.as_raw_fd(), client_r.as_raw_fd(), 10, 10).is_err());
        assert!(OwnerPipe::from_fds(1 << 20, (1 << 20) + 1, 10, 10).unwrap_err().to_string().contains("descriptor"));
    }
}
