//! The viewer's front door: a TCP listener in front of the Foxglove SDK's WebSocket
//! server, so that the protocol's own subprotocol name is accepted as well as the SDK's.
//!
//! The Foxglove WebSocket protocol's specification names its subprotocol
//! `foxglove.websocket.v1`; the official client library (`@foxglove/ws-protocol`'s
//! `FoxgloveClient`, which Lichtblick uses) offers only that name. The SDK's server
//! (the `foxglove` crate) accepts only `foxglove.sdk.v1` and `foxglove.sdk.v1.1`, the same
//! protocol under its newer names, and answers the other with HTTP 400. The door reads each
//! connection's upgrade request; one that offers `foxglove.websocket.v1` and none of the
//! SDK's names is passed on offering `foxglove.sdk.v1`, and the server's answer names the
//! subprotocol the client offered. Every other byte goes through unchanged, both ways.

use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::thread;
use std::time::Duration;

/// The subprotocol name of the protocol's specification.
pub const SPEC_SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// The SDK server's name for the same protocol.
pub const SDK_SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// The most bytes of an HTTP head the door reads before it gives up on a connection.
const HEAD_LIMIT: usize = 16 * 1024;
/// How long a client may take to send its upgrade request.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);

/// The header line that names the subprotocols, rewritten for the server when the client
/// offers only the specification's name: `(new head, renamed)`.
pub fn request_for_server(head: &str) -> (String, bool) {
    let mut renamed = false;
    let lines: Vec<String> = head
        .split("\r\n")
        .map(|line| {
            let Some((name, value)) = line.split_once(':') else { return line.to_owned() };
            if !name.trim().eq_ignore_ascii_case("sec-websocket-protocol") {
                return line.to_owned();
            }
            let offered: Vec<&str> = value.split(',').map(str::trim).collect();
            let sdk = offered.iter().any(|p| p.starts_with("foxglove.sdk."));
            if sdk || !offered.contains(&SPEC_SUBPROTOCOL) {
                return line.to_owned();
            }
            renamed = true;
            let rewritten: Vec<&str> =
                offered.iter().map(|p| if *p == SPEC_SUBPROTOCOL { SDK_SUBPROTOCOL } else { p }).collect();
            format!("{name}: {}", rewritten.join(", "))
        })
        .collect();
    (lines.join("\r\n"), renamed)
}

/// The server's answer with the subprotocol it chose named as the client offered it.
pub fn response_for_client(head: &str) -> String {
    head.split("\r\n")
        .map(|line| match line.split_once(':') {
            Some((name, value))
                if name.trim().eq_ignore_ascii_case("sec-websocket-protocol") && value.trim() == SDK_SUBPROTOCOL =>
            {
                format!("{name}: {SPEC_SUBPROTOCOL}")
            }
            _ => line.to_owned(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

/// Reads up to the end of an HTTP head (`\r\n\r\n`): the head (without the blank line)
/// and whatever came after it in the same reads.
fn read_head(s: &mut TcpStream) -> io::Result<(String, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            buf.truncate(end);
            let head = String::from_utf8(buf).map_err(|_| io::Error::other("an HTTP head that is not UTF-8"))?;
            return Ok((head, rest));
        }
        if buf.len() > HEAD_LIMIT {
            return Err(io::Error::other(format!("an HTTP head over {HEAD_LIMIT} bytes")));
        }
        let n = s.read(&mut chunk)?;
        if n == 0 {
            return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "the connection closed inside its HTTP head"));
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// One client: the heads across (rewritten where needed), then the bytes both ways until
/// either side closes.
fn serve(mut client: TcpStream, server: SocketAddr) -> io::Result<()> {
    client.set_read_timeout(Some(HEAD_TIMEOUT))?;
    let (head, rest) = read_head(&mut client)?;
    let (head, renamed) = request_for_server(&head);
    let mut upstream = TcpStream::connect(server)?;
    upstream.set_nodelay(true)?;
    client.set_nodelay(true)?;
    upstream.write_all(head.as_bytes())?;
    upstream.write_all(b"\r\n\r\n")?;
    upstream.write_all(&rest)?;
    let (answer, rest) = read_head(&mut upstream)?;
    let answer = if renamed { response_for_client(&answer) } else { answer };
    client.write_all(answer.as_bytes())?;
    client.write_all(b"\r\n\r\n")?;
    client.write_all(&rest)?;
    client.set_read_timeout(None)?;
    let (mut c_read, mut u_write) = (client.try_clone()?, upstream.try_clone()?);
    let up = thread::Builder::new().name("view-door-up".into()).spawn(move || {
        let _ = io::copy(&mut c_read, &mut u_write);
        let _ = u_write.shutdown(Shutdown::Write);
    })?;
    let _ = io::copy(&mut upstream, &mut client);
    let _ = client.shutdown(Shutdown::Both);
    let _ = upstream.shutdown(Shutdown::Both);
    let _ = up.join();
    Ok(())
}

/// Listens on `listener` and passes each connection to the server at `server` (the SDK's,
/// on loopback), each on a thread of its own. Runs until the process ends.
pub fn open(listener: TcpListener, server: SocketAddr) -> io::Result<()> {
    thread::Builder::new().name("view-door".into()).spawn(move || {
        for conn in listener.incoming() {
            let Ok(conn) = conn else { continue };
            // A client that cannot be served is that client's failure, not the viewer's.
            let _ = thread::Builder::new().name("view-client".into()).spawn(move || serve(conn, server));
        }
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQUEST: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
                           Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13";

    #[test]
    fn the_specifications_name_alone_is_offered_to_the_server_as_the_sdks() {
        let (head, renamed) = request_for_server(&format!("{REQUEST}\r\nSec-WebSocket-Protocol: foxglove.websocket.v1"));
        assert!(renamed);
        assert!(head.ends_with("\r\nSec-WebSocket-Protocol: foxglove.sdk.v1"), "{head}");
        assert!(head.starts_with(REQUEST), "the other lines are unchanged: {head}");
        // Any case of the header's name, and beside other offers.
        let (head, renamed) = request_for_server(&format!("{REQUEST}\r\nsec-websocket-protocol: x, foxglove.websocket.v1"));
        assert!(renamed);
        assert!(head.ends_with("sec-websocket-protocol: x, foxglove.sdk.v1"), "{head}");
    }

    #[test]
    fn a_client_that_offers_an_sdk_name_or_none_is_passed_unchanged() {
        for protocols in ["foxglove.sdk.v1, foxglove.websocket.v1", "foxglove.sdk.v1.1", "other"] {
            let request = format!("{REQUEST}\r\nSec-WebSocket-Protocol: {protocols}");
            assert_eq!(request_for_server(&request), (request.clone(), false));
        }
        assert_eq!(request_for_server(REQUEST), (REQUEST.to_owned(), false));
    }

    #[test]
    fn the_answer_names_the_subprotocol_the_client_offered() {
        let answer = "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nSec-WebSocket-Protocol: foxglove.sdk.v1";
        let back = response_for_client(answer);
        assert_eq!(back, answer.replace("foxglove.sdk.v1", "foxglove.websocket.v1"));
        // The accept key is computed from the client's key alone, so it stands.
        let with_key = format!("{answer}\r\nSec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=");
        assert!(response_for_client(&with_key).ends_with("Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo="));
    }
}
