//! [`Outbox`]: the datagrams of one decision step, handed to the kernel together.
//!
//! A decision step at 200 UAVs sends 200 coordination actions (and, with MAAC or a shared team
//! map, blocks to every UAV). One `send_to` each costs a system call each; on Linux the outbox
//! gives the kernel up to [`BATCH`] datagrams per `sendmmsg(2)` call instead. Each datagram keeps
//! its own destination and its own result: a datagram the kernel refuses (a firewall's `EPERM`,
//! an unreachable address) is reported for that datagram alone and the rest still go, the way
//! one `send_to` per datagram behaves. When the socket's buffer is full the outbox waits for it
//! to drain (through tokio's readiness, never blocking the thread) and goes on.
//!
//! Elsewhere than Linux the same interface sends one datagram at a time.

use std::io;
use std::net::SocketAddr;
use std::ops::Range;

use tokio::net::UdpSocket;

/// Most datagrams per system call (the kernel's own limit, `UIO_MAXIOV`, is 1024).
pub const BATCH: usize = 256;

/// Datagrams waiting to be sent, in order, in one reused byte buffer. Nothing is allocated
/// per send once the buffers have grown to a step's size: the system call's headers, slices
/// and addresses are kept from batch to batch too.
#[derive(Debug, Default)]
pub struct Outbox {
    bytes: Vec<u8>,
    items: Vec<(Range<usize>, SocketAddr)>,
    #[cfg(target_os = "linux")]
    call: linux::Call,
}

impl Outbox {
    /// An empty outbox.
    pub fn new() -> Self {
        Self::default()
    }

    /// Queues `datagram` for `to`; returns its index in this batch (the order of
    /// [`Self::flush`]'s results).
    pub fn push(&mut self, datagram: &[u8], to: SocketAddr) -> usize {
        let start = self.bytes.len();
        self.bytes.extend_from_slice(datagram);
        self.items.push((start..self.bytes.len(), to));
        self.items.len() - 1
    }

    /// Queues the datagram `encode` appends to the outbox's buffer (no buffer of its own), for
    /// `to`; its index, or `encode`'s error (then nothing is queued).
    pub fn push_with<E>(
        &mut self,
        to: SocketAddr,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<usize, E>,
    ) -> Result<usize, E> {
        let start = self.bytes.len();
        if let Err(error) = encode(&mut self.bytes) {
            self.bytes.truncate(start);
            return Err(error);
        }
        self.items.push((start..self.bytes.len(), to));
        Ok(self.items.len() - 1)
    }

    /// Datagrams queued.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Sends every queued datagram in order and empties the outbox (keeping its buffers);
    /// `result(index, destination, outcome)` is called once per datagram, in order.
    pub async fn flush(
        &mut self,
        socket: &UdpSocket,
        mut result: impl FnMut(usize, SocketAddr, io::Result<()>),
    ) {
        let Self {
            bytes,
            items,
            #[cfg(target_os = "linux")]
            call,
        } = self;
        let mut result = |i: usize, outcome| result(i, items[i].1, outcome);
        let mut next = 0;
        while next < items.len() {
            let end = (next + BATCH).min(items.len());
            #[cfg(target_os = "linux")]
            let sent = call.send(socket, bytes, &items[next..end]);
            #[cfg(not(target_os = "linux"))]
            let sent = send_one(socket, bytes, &items[next]);
            match sent {
                Ok(sent) if sent > 0 => {
                    (next..next + sent).for_each(|i| result(i, Ok(())));
                    next += sent;
                }
                Ok(_) => {}
                Err(error) if error.kind() == io::ErrorKind::WouldBlock => {
                    if let Err(error) = socket.writable().await {
                        // the socket itself is gone: every datagram left fails with it
                        let kind = error.kind();
                        (next..items.len()).for_each(|i| result(i, Err(kind.into())));
                        break;
                    }
                }
                Err(error) => {
                    // the first datagram of the batch was refused: it alone fails
                    result(next, Err(error));
                    next += 1;
                }
            }
        }
        bytes.clear();
        items.clear();
    }
}

/// One datagram, `item` of `bytes` (where there is no `sendmmsg`): 1, or its error.
#[cfg(not(target_os = "linux"))]
fn send_one(
    socket: &UdpSocket,
    bytes: &[u8],
    (range, to): &(Range<usize>, SocketAddr),
) -> io::Result<usize> {
    socket.try_send_to(&bytes[range.clone()], *to).map(|_| 1)
}

/// `sendmmsg(2)` through nix, with its buffers kept between calls.
#[cfg(target_os = "linux")]
mod linux {
    use std::io::{self, IoSlice};
    use std::net::SocketAddr;
    use std::ops::Range;
    use std::os::fd::AsRawFd;

    use nix::sys::socket::{MsgFlags, MultiHeaders, SockaddrStorage, sendmmsg};
    use tokio::net::UdpSocket;

    use super::BATCH;

    /// The buffers of one `sendmmsg` call, reused: the message headers (room for [`BATCH`]),
    /// each datagram's slice and destination.
    pub(super) struct Call {
        headers: MultiHeaders<SockaddrStorage>,
        /// Always empty between calls (it holds borrows of the outbox's bytes during one).
        slices: Vec<[IoSlice<'static>; 1]>,
        addresses: Vec<Option<SockaddrStorage>>,
    }

    impl Default for Call {
        fn default() -> Self {
            Self {
                headers: MultiHeaders::preallocate(BATCH, None),
                slices: Vec::with_capacity(BATCH),
                addresses: Vec::with_capacity(BATCH),
            }
        }
    }

    // SAFETY: `MultiHeaders` is not `Send` only because its message headers hold raw pointers.
    // Those point at the slices and addresses of one `send` call: `send` writes them, the
    // kernel reads them during that call, and `send` borrows everything they point at for
    // its whole duration. Between calls nothing reads them, and nothing else holds them, so
    // moving a `Call` to another thread (a runtime moving the CP's task) races with nothing.
    #[allow(unsafe_code)]
    unsafe impl Send for Call {}

    impl std::fmt::Debug for Call {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("Call").finish_non_exhaustive()
        }
    }

    impl Call {
        /// Hands `items` (at most [`BATCH`], each a range of `bytes` and its destination) to
        /// the kernel in one call: how many went, or the error of the first.
        pub(super) fn send(
            &mut self,
            socket: &UdpSocket,
            bytes: &[u8],
            items: &[(Range<usize>, SocketAddr)],
        ) -> io::Result<usize> {
            // the kept vector, lent for this call's borrows of `bytes` and given back empty
            let mut slices: Vec<[IoSlice<'_>; 1]> =
                crate::recycle::emptied(std::mem::take(&mut self.slices));
            slices.extend(
                items
                    .iter()
                    .map(|(range, _)| [IoSlice::new(&bytes[range.clone()])]),
            );
            self.addresses.clear();
            self.addresses
                .extend(items.iter().map(|(_, to)| Some(SockaddrStorage::from(*to))));
            let (headers, addresses) = (&mut self.headers, &self.addresses);
            let sent = socket.try_io(tokio::io::Interest::WRITABLE, || {
                sendmmsg(
                    socket.as_raw_fd(),
                    headers,
                    &slices,
                    addresses,
                    [],
                    MsgFlags::empty(),
                )
                .map(Iterator::count)
                .map_err(io::Error::from)
            });
            self.slices = crate::recycle::emptied(slices);
            sent
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn bound() -> UdpSocket {
        UdpSocket::bind("127.0.0.1:0").await.unwrap()
    }

    #[tokio::test]
    async fn every_datagram_reaches_its_own_destination_in_order_and_whole() {
        let sender = bound().await;
        let receivers = [bound().await, bound().await, bound().await];
        let mut outbox = Outbox::new();
        // more than one batch, spread over three destinations; every other one written in place
        let n = BATCH + 44;
        for i in 0..n {
            let to = receivers[i % 3].local_addr().unwrap();
            let datagram = vec![(i % 251) as u8; 1 + i % 97];
            let at = if i % 2 == 0 {
                outbox.push(&datagram, to)
            } else {
                outbox
                    .push_with(to, |buf| {
                        buf.extend_from_slice(&datagram);
                        Ok::<_, ()>(datagram.len())
                    })
                    .unwrap()
            };
            assert_eq!(at, i);
        }
        // a failed encoding queues nothing
        assert!(
            outbox
                .push_with(receivers[0].local_addr().unwrap(), |buf| {
                    buf.extend_from_slice(b"half");
                    Err(())
                })
                .is_err()
        );
        assert_eq!(outbox.len(), n);
        let mut results = Vec::new();
        outbox
            .flush(&sender, |i, _, r| results.push((i, r.is_ok())))
            .await;
        assert!(outbox.is_empty());
        assert_eq!(results, (0..n).map(|i| (i, true)).collect::<Vec<_>>());
        let mut buf = [0u8; 256];
        for i in 0..n {
            let (len, from) = receivers[i % 3].recv_from(&mut buf).await.unwrap();
            assert_eq!(from, sender.local_addr().unwrap());
            assert_eq!(
                &buf[..len],
                &vec![(i % 251) as u8; 1 + i % 97][..],
                "datagram {i}"
            );
        }
    }

    #[tokio::test]
    async fn a_refused_datagram_fails_alone_and_the_rest_still_go() {
        let sender = bound().await;
        let receiver = bound().await;
        let good = receiver.local_addr().unwrap();
        // an IPv6 destination on an IPv4 socket: refused by the kernel for that datagram only
        let bad: SocketAddr = "[::1]:9".parse().unwrap();
        let mut outbox = Outbox::new();
        outbox.push(b"one", good);
        outbox.push(b"refused", bad);
        outbox.push(b"three", good);
        let mut results = Vec::new();
        outbox
            .flush(&sender, |i, _, r| results.push((i, r.is_ok())))
            .await;
        assert_eq!(results, vec![(0, true), (1, false), (2, true)]);
        let mut buf = [0u8; 16];
        for want in [&b"one"[..], b"three"] {
            let (len, _) = receiver.recv_from(&mut buf).await.unwrap();
            assert_eq!(&buf[..len], want);
        }
        // the outbox is reusable after a failure
        outbox.push(b"again", good);
        outbox.flush(&sender, |_, _, r| assert!(r.is_ok())).await;
        let (len, _) = receiver.recv_from(&mut buf).await.unwrap();
        assert_eq!(&buf[..len], b"again");
    }
}
