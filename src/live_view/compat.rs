//! The live view's front door: the address the user gave is ours, and each connection is
//! relayed to the foxglove crate's server on a loopback port of its own.
//!
//! Why: the crate's server (0.30.3) accepts only the subprotocols `foxglove.sdk.v1` and
//! `foxglove.sdk.v1.1`, whereas the open-source viewers — Foxglove Studio 1.48 and the
//! `@foxglove/ws-protocol` client it is built on — offer only `foxglove.websocket.v1`, the
//! same protocol under its older name (the crate's `sdk.v1` is the one whose advertisements
//! carry their schemas inline, as `websocket.v1`'s do). So the relay reads the client's
//! HTTP upgrade request, and if it offers `foxglove.websocket.v1` and no `foxglove.sdk.*`,
//! asks the server for `foxglove.sdk.v1` instead and names the subprotocol back to the
//! client as it asked for it. Nothing else is touched (`Sec-WebSocket-Accept` depends only
//! on the key); after the two heads, bytes are copied both ways as they come.
//!
//! A client that stops reading stops its relay's copy, and so the server's writes to it:
//! the server's outbox for that client fills and drops, as without the relay.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

/// The subprotocol the open-source viewers offer.
pub(crate) const LEGACY_SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// What the crate's server is asked for in its place.
pub(crate) const SDK_SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// An HTTP head longer than this is not a WebSocket upgrade we serve.
const MAX_HEAD_BYTES: usize = 16 << 10;
/// A client has this long to send its upgrade request.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);

const HEADER: &str = "sec-websocket-protocol";

/// The request head to send on, and whether the subprotocol was renamed.
pub(crate) fn rewrite_request(head: &str) -> (String, bool) {
    let offered: Vec<String> = head
        .split("\r\n")
        .filter_map(header_value)
        .flat_map(|v| {
            v.split(',')
                .map(|p| p.trim().to_string())
                .collect::<Vec<_>>()
        })
        .collect();
    let sdk = offered.iter().any(|p| p.starts_with("foxglove.sdk."));
    if sdk || !offered.iter().any(|p| p == LEGACY_SUBPROTOCOL) {
        return (head.to_string(), false);
    }
    let lines: Vec<String> = head
        .split("\r\n")
        .map(|line| match header_value(line) {
            Some(_) => format!("Sec-WebSocket-Protocol: {SDK_SUBPROTOCOL}"),
            None => line.to_string(),
        })
        .collect();
    (lines.join("\r\n"), true)
}

/// The response head to send back: with `renamed`, the subprotocol the client asked for.
pub(crate) fn rewrite_response(head: &str, renamed: bool) -> String {
    if !renamed {
        return head.to_string();
    }
    head.split("\r\n")
        .map(|line| match header_value(line) {
            Some(v) if v.trim() == SDK_SUBPROTOCOL => {
                format!("Sec-WebSocket-Protocol: {LEGACY_SUBPROTOCOL}")
            }
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

/// The value of a `Sec-WebSocket-Protocol` header line.
fn header_value(line: &str) -> Option<&str> {
    let (name, value) = line.split_once(':')?;
    name.trim().eq_ignore_ascii_case(HEADER).then_some(value)
}

/// Reads up to the end of an HTTP head (`\r\n\r\n`): the head with its terminator, and what
/// came after it.
fn read_head(stream: &mut impl Read) -> std::io::Result<(String, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            let head = String::from_utf8(buf).map_err(|_| {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    "the HTTP head is not UTF-8",
                )
            })?;
            return Ok((head, rest));
        }
        if buf.len() > MAX_HEAD_BYTES {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "the HTTP head is too long",
            ));
        }
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// Connections relayed at once; more are answered 503 and closed (each takes two threads,
/// and an address open to a network must not let anyone start threads without end).
pub(crate) const MAX_CONNECTIONS: usize = 16;

const BUSY: &[u8] =
    b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n";

/// Accepts on `listener` until `stop` is set (and a connection wakes it), relaying each
/// connection to `server` on a thread of its own, at most `max_connections` at once.
pub fn accept(
    listener: TcpListener,
    server: SocketAddr,
    stop: Arc<AtomicBool>,
    max_connections: usize,
) {
    let active = Arc::new(AtomicUsize::new(0));
    for client in listener.incoming() {
        if stop.load(Ordering::Acquire) {
            return;
        }
        let Ok(mut client) = client else { continue };
        if active.load(Ordering::Acquire) >= max_connections {
            let _ = client.write_all(BUSY);
            continue;
        }
        active.fetch_add(1, Ordering::AcqRel);
        let done = Arc::clone(&active);
        let spawned = std::thread::Builder::new()
            .name("gaze-live-relay".into())
            .spawn(move || {
                // A relay that fails ends its own connection only.
                let _ = relay(client, server);
                done.fetch_sub(1, Ordering::AcqRel);
            });
        if spawned.is_err() {
            active.fetch_sub(1, Ordering::AcqRel);
        }
    }
}

/// One connection: the two heads (renamed if need be), then bytes both ways.
fn relay(mut client: TcpStream, server: SocketAddr) -> std::io::Result<()> {
    client.set_nodelay(true)?;
    client.set_read_timeout(Some(HEAD_TIMEOUT))?;
    let (head, rest) = read_head(&mut client)?;
    client.set_read_timeout(None)?;
    let (head, renamed) = rewrite_request(&head);
    let mut upstream = TcpStream::connect(server)?;
    upstream.set_nodelay(true)?;
    upstream.write_all(head.as_bytes())?;
    upstream.write_all(&rest)?;
    let (response, rest) = read_head(&mut upstream)?;
    client.write_all(rewrite_response(&response, renamed).as_bytes())?;
    client.write_all(&rest)?;
    let (mut from_client, mut to_server) = (client.try_clone()?, upstream.try_clone()?);
    let up = std::thread::Builder::new()
        .name("gaze-live-relay".into())
        .spawn(move || {
            let _ = std::io::copy(&mut from_client, &mut to_server);
            let _ = to_server.shutdown(Shutdown::Write);
        })?;
    let _ = std::io::copy(&mut upstream, &mut client);
    let _ = client.shutdown(Shutdown::Both);
    let _ = upstream.shutdown(Shutdown::Both);
    let _ = up.join();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const STUDIO_REQUEST: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nConnection: Upgrade\r\n\
        Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\
        sec-websocket-protocol: foxglove.websocket.v1\r\n\r\n";

    #[test]
    fn a_legacy_request_is_renamed_and_its_response_named_back() {
        let (head, renamed) = rewrite_request(STUDIO_REQUEST);
        assert!(renamed);
        assert!(
            head.contains("\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{head}"
        );
        assert!(!head.contains("websocket.v1"), "{head}");
        // Everything else as it was, the terminator too.
        assert!(head.starts_with("GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\n"));
        assert!(head.contains("Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"));
        assert!(head.ends_with("\r\n\r\n"));
        let response = "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n\
            sec-websocket-protocol: foxglove.sdk.v1\r\n\
            sec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n\r\n";
        let back = rewrite_response(response, true);
        assert!(
            back.contains("\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n"),
            "{back}"
        );
        assert!(back.contains("sec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n"));
        assert!(back.ends_with("\r\n\r\n"));
    }

    #[test]
    fn a_request_that_offers_the_sdk_protocol_or_no_foxglove_one_is_left_alone() {
        for offered in [
            "foxglove.sdk.v1",
            "foxglove.websocket.v1, foxglove.sdk.v1.1",
            "something.else",
        ] {
            let request = STUDIO_REQUEST.replace("foxglove.websocket.v1", offered);
            let (head, renamed) = rewrite_request(&request);
            assert!(!renamed, "{offered}");
            assert_eq!(head, request);
            let response = "HTTP/1.1 101\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n";
            assert_eq!(rewrite_response(response, false), response);
        }
        // No subprotocol header at all.
        let bare = "GET / HTTP/1.1\r\nHost: x\r\n\r\n";
        assert_eq!(rewrite_request(bare), (bare.to_string(), false));
    }

    #[test]
    fn connections_beyond_the_limit_are_answered_busy() {
        // An upstream that takes connections and never answers: each relay holds its slot.
        let upstream = TcpListener::bind("127.0.0.1:0").unwrap();
        let server = upstream.local_addr().unwrap();
        let held = std::thread::spawn(move || upstream.incoming().take(2).collect::<Vec<_>>());
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let accepting = Arc::clone(&stop);
        let acceptor = std::thread::spawn(move || accept(listener, server, accepting, 2));
        let mut relayed = Vec::new();
        for _ in 0..2 {
            let mut c = TcpStream::connect(addr).unwrap();
            c.write_all(STUDIO_REQUEST.as_bytes()).unwrap();
            relayed.push(c);
        }
        let upstreams = held.join().unwrap();
        assert_eq!(upstreams.len(), 2, "both relays reached the server");
        let mut third = TcpStream::connect(addr).unwrap();
        third
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut answer = String::new();
        third.read_to_string(&mut answer).unwrap();
        assert!(answer.starts_with("HTTP/1.1 503"), "{answer:?}");
        stop.store(true, Ordering::Release);
        drop(TcpStream::connect(addr));
        acceptor.join().unwrap();
    }

    #[test]
    fn a_head_is_read_to_its_end_and_the_rest_kept() {
        let bytes = b"GET / HTTP/1.1\r\nA: b\r\n\r\n\x81\x00tail".to_vec();
        let (head, rest) = read_head(&mut bytes.as_slice()).unwrap();
        assert_eq!(head, "GET / HTTP/1.1\r\nA: b\r\n\r\n");
        assert_eq!(rest, b"\x81\x00tail");
        // Cut short, or endless: errors, not a hang or a panic.
        assert!(read_head(&mut &b"GET / HTTP/1.1\r\n"[..]).is_err());
        let endless = vec![b'a'; MAX_HEAD_BYTES + 4096];
        assert!(read_head(&mut endless.as_slice()).is_err());
    }
}
