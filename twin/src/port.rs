//! The byte transport under the serial bus: a [`Port`] trait with bounded timeouts, and three
//! implementations:
//! - [`mem_pipe`]: an in-memory duplex pipe (tests; host and emulator in one process);
//! - [`FdPort::open_pty`]: a pseudo-terminal; the emulator holds the master, the host opens the
//!   slave path like any serial device;
//! - [`FdPort::open_serial`]: a serial device path (`/dev/ttyUSB0`, `/dev/pts/N`), raw 8N1 via termios.
//!
//! Every read and write has a bounded timeout; a peer that disappears (device unplugged, emulator
//! killed, pipe dropped) gives [`TwinError::PortGone`], never a hang.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::error::{Result, TwinError};

/// A byte stream to a device (or to the host, on the device side).
pub trait Port: Send {
    /// A name for messages (device path, `mem:host`, ...).
    fn name(&self) -> &str;
    /// Reads what is available, waiting at most `timeout` for the first byte. `Ok(0)`: timed out.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize>;
    /// Writes all of `bytes`, waiting at most `timeout` in total.
    fn write_all(&mut self, bytes: &[u8], timeout: Duration) -> Result<()>;
    /// Discards received bytes not yet read.
    fn clear_input(&mut self) -> Result<()>;
    /// Waits until written bytes have left (serial: `tcdrain`), bounded by the write timeout of the OS.
    fn flush(&mut self) -> Result<()> {
        Ok(())
    }
    /// Closes and opens the port again (after it was gone). Not every port can.
    fn reopen(&mut self) -> Result<()> {
        Err(TwinError::Unsupported {
            what: "reopen",
            by: self.name().to_owned(),
        })
    }
}

impl<P: Port + ?Sized> Port for Box<P> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        (**self).read(buf, timeout)
    }
    fn write_all(&mut self, bytes: &[u8], timeout: Duration) -> Result<()> {
        (**self).write_all(bytes, timeout)
    }
    fn clear_input(&mut self) -> Result<()> {
        (**self).clear_input()
    }
    fn flush(&mut self) -> Result<()> {
        (**self).flush()
    }
    fn reopen(&mut self) -> Result<()> {
        (**self).reopen()
    }
}

#[derive(Debug, Default)]
struct ChanState {
    data: VecDeque<u8>,
    /// The writer or the reader end was dropped.
    closed: bool,
}

#[derive(Debug, Default)]
struct Chan {
    state: Mutex<ChanState>,
    cv: Condvar,
}

impl Chan {
    fn close(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.closed = true;
        }
        self.cv.notify_all();
    }
}

/// One end of an in-memory duplex pipe. Dropping it makes the other end's reads (after the
/// buffered bytes) and writes fail with [`TwinError::PortGone`].
#[derive(Debug)]
pub struct MemPort {
    name: String,
    rx: Arc<Chan>,
    tx: Arc<Chan>,
}

/// A connected pair of in-memory ports: `(host, device)`.
pub fn mem_pipe() -> (MemPort, MemPort) {
    let a = Arc::new(Chan::default());
    let b = Arc::new(Chan::default());
    (
        MemPort {
            name: "mem:host".into(),
            rx: a.clone(),
            tx: b.clone(),
        },
        MemPort {
            name: "mem:device".into(),
            rx: b,
            tx: a,
        },
    )
}

impl MemPort {
    fn gone(&self, reason: &str) -> TwinError {
        TwinError::PortGone {
            port: self.name.clone(),
            reason: reason.into(),
        }
    }
}

impl Drop for MemPort {
    fn drop(&mut self) {
        self.rx.close();
        self.tx.close();
    }
}

impl Port for MemPort {
    fn name(&self) -> &str {
        &self.name
    }
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        let deadline = Instant::now() + timeout;
        let mut s = self
            .rx
            .state
            .lock()
            .map_err(|_| self.gone("lock poisoned"))?;
        loop {
            if !s.data.is_empty() {
                let n = buf.len().min(s.data.len());
                for (dst, src) in buf.iter_mut().zip(s.data.drain(..n)) {
                    *dst = src;
                }
                return Ok(n);
            }
            if s.closed {
                return Err(self.gone("peer closed the pipe"));
            }
            let now = Instant::now();
            if now >= deadline || buf.is_empty() {
                return Ok(0);
            }
            s = self
                .rx
                .cv
                .wait_timeout(s, deadline - now)
                .map_err(|_| self.gone("lock poisoned"))?
                .0;
        }
    }
    fn write_all(&mut self, bytes: &[u8], _timeout: Duration) -> Result<()> {
        let mut s = self
            .tx
            .state
            .lock()
            .map_err(|_| self.gone("lock poisoned"))?;
        if s.closed {
            return Err(self.gone("peer closed the pipe"));
        }
        s.data.extend(bytes);
        drop(s);
        self.tx.cv.notify_all();
        Ok(())
    }
    fn clear_input(&mut self) -> Result<()> {
        let mut s = self
            .rx
            .state
            .lock()
            .map_err(|_| self.gone("lock poisoned"))?;
        s.data.clear();
        Ok(())
    }
}

#[cfg(unix)]
pub use fd::FdPort;

#[cfg(unix)]
mod fd {
    use std::ffi::{CStr, CString};
    use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
    use std::path::{Path, PathBuf};
    use std::time::{Duration, Instant};

    use super::Port;
    use crate::error::{Result, TwinError};

    /// A port over a Unix file descriptor: a serial device, or the master side of a pseudo-terminal.
    #[derive(Debug)]
    pub struct FdPort {
        fd: Option<OwnedFd>,
        name: String,
        /// Device path to reopen (serial devices only).
        path: Option<PathBuf>,
        baud: u32,
        /// The pty slave, kept open by the master's owner so the master never sees a hang-up while
        /// no host has the slave open.
        _slave_hold: Option<OwnedFd>,
    }

    fn errno() -> std::io::Error {
        std::io::Error::last_os_error()
    }

    fn baud_constant(baud: u32) -> Option<libc::speed_t> {
        Some(match baud {
            9600 => libc::B9600,
            19200 => libc::B19200,
            38400 => libc::B38400,
            57600 => libc::B57600,
            115200 => libc::B115200,
            230400 => libc::B230400,
            460800 => libc::B460800,
            500000 => libc::B500000,
            921600 => libc::B921600,
            1_000_000 => libc::B1000000,
            2_000_000 => libc::B2000000,
            3_000_000 => libc::B3000000,
            4_000_000 => libc::B4000000,
            _ => return None,
        })
    }

    /// Raw 8N1, no flow control, reads return what is there.
    fn make_raw(fd: RawFd, baud: Option<libc::speed_t>) -> std::io::Result<()> {
        // SAFETY: termios is plain data; tcgetattr fills it for a valid fd.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(fd, &mut t) != 0 {
                return Err(errno());
            }
            libc::cfmakeraw(&mut t);
            t.c_cflag |= libc::CLOCAL | libc::CREAD;
            t.c_cflag &= !(libc::CRTSCTS | libc::CSTOPB | libc::PARENB);
            t.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY);
            t.c_cc[libc::VMIN] = 1;
            t.c_cc[libc::VTIME] = 0;
            if let Some(b) = baud
                && (libc::cfsetispeed(&mut t, b) != 0 || libc::cfsetospeed(&mut t, b) != 0)
            {
                return Err(errno());
            }
            if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
                return Err(errno());
            }
        }
        Ok(())
    }

    fn set_nonblocking(fd: RawFd) -> std::io::Result<()> {
        // SAFETY: fcntl on a valid fd.
        unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFL);
            if flags < 0 || libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) < 0 {
                return Err(errno());
            }
        }
        Ok(())
    }

    /// Waits for `events` on `fd` at most `timeout`; returns revents (0 on timeout).
    fn wait(fd: RawFd, events: libc::c_short, timeout: Duration) -> std::io::Result<libc::c_short> {
        let mut p = libc::pollfd {
            fd,
            events,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        loop {
            // SAFETY: one valid pollfd; ts valid for the call.
            let r = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
            if r >= 0 {
                return Ok(if r == 0 { 0 } else { p.revents });
            }
            let e = errno();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e);
            }
        }
    }

    impl FdPort {
        /// Opens a serial device as raw 8N1 at `baud` (a standard rate; a pty ignores it).
        pub fn open_serial(path: impl AsRef<Path>, baud: u32) -> Result<Self> {
            let path = path.as_ref();
            let name = path.display().to_string();
            let speed = baud_constant(baud).ok_or_else(|| TwinError::Unsupported {
                what: "this baud rate",
                by: name.clone(),
            })?;
            let fd = Self::open_fd(path, &name, speed)?;
            Ok(Self {
                fd: Some(fd),
                name,
                path: Some(path.to_owned()),
                baud,
                _slave_hold: None,
            })
        }

        fn open_fd(path: &Path, name: &str, speed: libc::speed_t) -> Result<OwnedFd> {
            let io = |source| TwinError::Io {
                path: name.to_owned(),
                source,
            };
            let c = CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| {
                io(std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "path contains NUL",
                ))
            })?;
            // SAFETY: valid C string; flags are plain ints.
            let raw = unsafe {
                libc::open(
                    c.as_ptr(),
                    libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
                )
            };
            if raw < 0 {
                let e = errno();
                return Err(if e.kind() == std::io::ErrorKind::NotFound {
                    TwinError::PortGone {
                        port: name.to_owned(),
                        reason: "no such device".into(),
                    }
                } else {
                    io(e)
                });
            }
            // SAFETY: raw is a fresh fd we own.
            let fd = unsafe { OwnedFd::from_raw_fd(raw) };
            make_raw(fd.as_raw_fd(), Some(speed)).map_err(io)?;
            // SAFETY: valid fd.
            unsafe { libc::tcflush(fd.as_raw_fd(), libc::TCIOFLUSH) };
            Ok(fd)
        }

        /// Creates a pseudo-terminal in raw mode: returns the master side as a port, and the slave's
        /// path (e.g. `/dev/pts/7`) for the other side to open with [`FdPort::open_serial`].
        pub fn open_pty() -> Result<(Self, PathBuf)> {
            let io = |source| TwinError::Io {
                path: "openpty".into(),
                source,
            };
            let (mut m, mut s): (libc::c_int, libc::c_int) = (-1, -1);
            // SAFETY: out-pointers valid; null name/termios/winsize are allowed.
            let r = unsafe {
                libc::openpty(
                    &mut m,
                    &mut s,
                    std::ptr::null_mut(),
                    std::ptr::null(),
                    std::ptr::null(),
                )
            };
            if r != 0 {
                return Err(io(errno()));
            }
            // SAFETY: both fds are fresh and ours.
            let (master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
            let mut buf = [0 as libc::c_char; 128];
            // SAFETY: buf is valid for its length.
            if unsafe { libc::ttyname_r(slave.as_raw_fd(), buf.as_mut_ptr(), buf.len()) } != 0 {
                return Err(io(errno()));
            }
            // SAFETY: ttyname_r wrote a NUL-terminated string.
            let path = PathBuf::from(
                unsafe { CStr::from_ptr(buf.as_ptr()) }
                    .to_string_lossy()
                    .into_owned(),
            );
            make_raw(slave.as_raw_fd(), None).map_err(io)?;
            set_nonblocking(master.as_raw_fd()).map_err(io)?;
            for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
                // SAFETY: valid fd; FD_CLOEXEC so children do not inherit the pty.
                unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
            }
            let name = format!("pty-master:{}", path.display());
            Ok((
                Self {
                    fd: Some(master),
                    name,
                    path: None,
                    baud: 0,
                    _slave_hold: Some(slave),
                },
                path,
            ))
        }

        fn raw(&self) -> Result<RawFd> {
            self.fd
                .as_ref()
                .map(|f| f.as_raw_fd())
                .ok_or_else(|| self.gone("closed"))
        }

        fn gone(&self, reason: &str) -> TwinError {
            TwinError::PortGone {
                port: self.name.clone(),
                reason: reason.to_owned(),
            }
        }

        fn classify(&self, e: std::io::Error) -> TwinError {
            match e.raw_os_error() {
                Some(libc::EIO | libc::ENXIO | libc::ENODEV | libc::EPIPE | libc::EBADF) => {
                    self.gone(&e.to_string())
                }
                _ => TwinError::Io {
                    path: self.name.clone(),
                    source: e,
                },
            }
        }
    }

    impl Port for FdPort {
        fn name(&self) -> &str {
            &self.name
        }

        fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize> {
            let fd = self.raw()?;
            let deadline = Instant::now() + timeout;
            loop {
                let now = Instant::now();
                let rev = wait(fd, libc::POLLIN, deadline.saturating_duration_since(now))
                    .map_err(|e| self.classify(e))?;
                if rev == 0 {
                    return Ok(0);
                }
                if rev & libc::POLLIN == 0
                    && rev & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0
                {
                    return Err(self.gone("hang-up"));
                }
                // SAFETY: buf valid for buf.len() bytes.
                let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
                if n > 0 {
                    return Ok(n as usize);
                }
                if n == 0 {
                    // Readable but nothing to read: end of file.
                    return Err(self.gone("end of file (hang-up)"));
                }
                let e = errno();
                if e.kind() != std::io::ErrorKind::WouldBlock
                    && e.kind() != std::io::ErrorKind::Interrupted
                {
                    return Err(self.classify(e));
                }
                if Instant::now() >= deadline {
                    return Ok(0);
                }
            }
        }

        fn write_all(&mut self, mut bytes: &[u8], timeout: Duration) -> Result<()> {
            let fd = self.raw()?;
            let deadline = Instant::now() + timeout;
            while !bytes.is_empty() {
                // SAFETY: bytes valid for its length.
                let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
                if n > 0 {
                    bytes = &bytes[n as usize..];
                    continue;
                }
                let e = errno();
                if n < 0
                    && e.kind() != std::io::ErrorKind::WouldBlock
                    && e.kind() != std::io::ErrorKind::Interrupted
                {
                    return Err(self.classify(e));
                }
                let now = Instant::now();
                if now >= deadline {
                    return Err(TwinError::Io {
                        path: self.name.clone(),
                        source: std::io::Error::new(
                            std::io::ErrorKind::TimedOut,
                            "write timed out (output buffer full)",
                        ),
                    });
                }
                let rev = wait(fd, libc::POLLOUT, deadline - now).map_err(|e| self.classify(e))?;
                if rev & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0
                    && rev & libc::POLLOUT == 0
                {
                    return Err(self.gone("hang-up"));
                }
            }
            Ok(())
        }

        fn clear_input(&mut self) -> Result<()> {
            let fd = self.raw()?;
            // SAFETY: valid fd. A pty master may refuse tcflush; reading until empty covers that.
            unsafe { libc::tcflush(fd, libc::TCIFLUSH) };
            let mut buf = [0u8; 1024];
            for _ in 0..64 {
                // SAFETY: buf valid.
                let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
                if n <= 0 {
                    break;
                }
            }
            Ok(())
        }

        fn flush(&mut self) -> Result<()> {
            if self.path.is_some() {
                let fd = self.raw()?;
                // SAFETY: valid fd.
                if unsafe { libc::tcdrain(fd) } != 0 {
                    return Err(self.classify(errno()));
                }
            }
            Ok(())
        }

        fn reopen(&mut self) -> Result<()> {
            let Some(path) = self.path.clone() else {
                return Err(TwinError::Unsupported {
                    what: "reopen",
                    by: self.name.clone(),
                });
            };
            self.fd = None;
            let speed = baud_constant(self.baud).ok_or_else(|| TwinError::Unsupported {
                what: "this baud rate",
                by: self.name.clone(),
            })?;
            self.fd = Some(Self::open_fd(&path, &self.name, speed)?);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mem_pipe_round_trip_timeout_and_gone() {
        let (mut a, mut b) = mem_pipe();
        a.write_all(b"hello", Duration::from_millis(10)).unwrap();
        let mut buf = [0u8; 16];
        assert_eq!(b.read(&mut buf, Duration::from_millis(10)).unwrap(), 5);
        assert_eq!(&buf[..5], b"hello");
        let t = Instant::now();
        assert_eq!(b.read(&mut buf, Duration::from_millis(20)).unwrap(), 0);
        assert!(t.elapsed() >= Duration::from_millis(20));
        a.write_all(b"x", Duration::ZERO).unwrap();
        drop(a);
        assert_eq!(b.read(&mut buf, Duration::from_millis(10)).unwrap(), 1);
        assert!(matches!(
            b.read(&mut buf, Duration::from_millis(10)),
            Err(TwinError::PortGone { .. })
        ));
        assert!(matches!(
            b.write_all(b"y", Duration::ZERO),
            Err(TwinError::PortGone { .. })
        ));
    }

    #[cfg(unix)]
    #[test]
    fn pty_round_trip_and_hangup() {
        let (mut master, path) = FdPort::open_pty().unwrap();
        let mut slave = FdPort::open_serial(&path, 1_000_000).unwrap();
        let bytes: Vec<u8> = (0..=255u8).collect(); // raw mode: every byte value passes unchanged
        slave.write_all(&bytes, Duration::from_millis(100)).unwrap();
        let mut got = vec![];
        let mut buf = [0u8; 512];
        while got.len() < bytes.len() {
            let n = master.read(&mut buf, Duration::from_millis(200)).unwrap();
            assert!(n > 0, "timed out after {} bytes", got.len());
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, bytes);
        master
            .write_all(&bytes, Duration::from_millis(100))
            .unwrap();
        let mut got = vec![];
        while got.len() < bytes.len() {
            let n = slave.read(&mut buf, Duration::from_millis(200)).unwrap();
            assert!(n > 0);
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, bytes);
        assert_eq!(slave.read(&mut buf, Duration::from_millis(5)).unwrap(), 0);
        drop(master);
        let t = Instant::now();
        assert!(matches!(
            slave.read(&mut buf, Duration::from_millis(500)),
            Err(TwinError::PortGone { .. })
        ));
        assert!(t.elapsed() < Duration::from_millis(400));
    }
}
