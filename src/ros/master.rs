//! A minimal ROS master probe: `getPid` over XML-RPC on a plain TCP connection, with a
//! deadline. roslibrust's master client has no timeouts (a hung master blocks it forever)
//! and no `getPid`; this probe is what lets `connect` fail within its budget, tell a refused
//! connection from a master that accepts and never answers, and lets the bridge notice a
//! master restart (a new PID) so it can register again.
//!
//! Only `http://HOST:PORT[/]` URIs; HTTP/1.0 so the master closes the connection after the
//! reply and the whole reply is read to the end.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use super::error::RosError;

/// Replies longer than this are not a getPid reply.
const MAX_REPLY_BYTES: u64 = 64 * 1024;

/// A master URI split into what a TCP connection needs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct MasterAddress {
    pub uri: String,
    pub host: String,
    pub port: u16,
}

impl MasterAddress {
    pub fn parse(uri: &str) -> Result<MasterAddress, RosError> {
        let invalid = |reason: &str| RosError::InvalidMasterUri {
            uri: uri.to_string(),
            reason: reason.to_string(),
        };
        let rest = uri
            .strip_prefix("http://")
            .ok_or_else(|| invalid("expected http://HOST:PORT"))?;
        let authority = rest.trim_end_matches('/');
        if authority.contains('/') {
            return Err(invalid("expected no path"));
        }
        let (host, port) = authority
            .rsplit_once(':')
            .ok_or_else(|| invalid("expected a port"))?;
        let port: u16 = port.parse().map_err(|_| invalid("port is not a number"))?;
        if host.is_empty() || port == 0 {
            return Err(invalid("expected a host and a port ≥ 1"));
        }
        Ok(MasterAddress {
            uri: uri.to_string(),
            host: host.to_string(),
            port,
        })
    }
}

/// Why a probe failed.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum ProbeError {
    /// No answer within the deadline; `connected` tells whether TCP got through.
    TimedOut { connected: bool },
    /// The TCP connection failed.
    Connect(String),
    /// The master answered something that is not a getPid reply.
    Reply(String),
}

impl ProbeError {
    /// The reason as `connect`'s error message shows it.
    pub fn reason(&self) -> String {
        match self {
            ProbeError::TimedOut { connected: false } => "no tcp connection".into(),
            ProbeError::TimedOut { connected: true } => {
                "it accepts connections but sends no xml-rpc reply".into()
            }
            ProbeError::Connect(reason) | ProbeError::Reply(reason) => reason.clone(),
        }
    }
}

fn connect_reason(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::ConnectionRefused => "connection refused".into(),
        _ => e.to_string(),
    }
}

/// The master's PID, or why it could not be had within `timeout`.
pub(crate) async fn master_pid(
    master: &MasterAddress,
    caller_id: &str,
    timeout: Duration,
) -> Result<u32, ProbeError> {
    let deadline = tokio::time::Instant::now() + timeout;
    let stream = match tokio::time::timeout_at(
        deadline,
        TcpStream::connect((master.host.as_str(), master.port)),
    )
    .await
    {
        Err(_) => return Err(ProbeError::TimedOut { connected: false }),
        Ok(Err(e)) => return Err(ProbeError::Connect(connect_reason(&e))),
        Ok(Ok(stream)) => stream,
    };
    match tokio::time::timeout_at(deadline, exchange(stream, master, caller_id)).await {
        Err(_) => Err(ProbeError::TimedOut { connected: true }),
        Ok(result) => result,
    }
}

async fn exchange(
    mut stream: TcpStream,
    master: &MasterAddress,
    caller_id: &str,
) -> Result<u32, ProbeError> {
    let body = format!(
        "<?xml version=\"1.0\"?><methodCall><methodName>getPid</methodName><params><param>\
         <value><string>{}</string></value></param></params></methodCall>",
        xml_escape(caller_id)
    );
    let request = format!(
        "POST / HTTP/1.0\r\nHost: {}:{}\r\nContent-Type: text/xml\r\nContent-Length: {}\r\n\r\n{}",
        master.host,
        master.port,
        body.len(),
        body
    );
    let io = |e: std::io::Error| ProbeError::Reply(format!("connection lost ({e})"));
    stream.write_all(request.as_bytes()).await.map_err(io)?;
    let mut reply = Vec::new();
    (&mut stream)
        .take(MAX_REPLY_BYTES)
        .read_to_end(&mut reply)
        .await
        .map_err(io)?;
    parse_pid_reply(&String::from_utf8_lossy(&reply))
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Parses `[code, status message, pid]` out of the HTTP reply.
fn parse_pid_reply(reply: &str) -> Result<u32, ProbeError> {
    let bad = |what: &str| ProbeError::Reply(format!("not a getPid reply ({what})"));
    let status_line = reply.lines().next().unwrap_or("");
    if !(status_line.starts_with("HTTP/1.") && status_line.contains(" 200")) {
        return Err(bad(&format!("status line {status_line:?}")));
    }
    let body = reply
        .split_once("\r\n\r\n")
        .map(|(_, body)| body)
        .ok_or_else(|| bad("no body"))?;
    if body.contains("<fault>") {
        return Err(bad("xml-rpc fault"));
    }
    // Integers are <int>N</int> or <i4>N</i4>; the first is the status code, the last the pid.
    let mut integers = Vec::new();
    for tag in ["int", "i4"] {
        let open = format!("<{tag}>");
        let close = format!("</{tag}>");
        let mut rest = body;
        while let Some(start) = rest.find(&open) {
            let after = &rest[start + open.len()..];
            let Some(end) = after.find(&close) else { break };
            integers.push((
                body.len() - rest.len() + start,
                after[..end].trim().to_string(),
            ));
            rest = &after[end..];
        }
    }
    integers.sort();
    let values: Vec<i64> = integers
        .iter()
        .map(|(_, text)| text.parse::<i64>().map_err(|_| bad("integer")))
        .collect::<Result<_, _>>()?;
    match values.as_slice() {
        [1, .., pid] if values.len() >= 2 => {
            u32::try_from(*pid).map_err(|_| bad(&format!("pid {pid}")))
        }
        [code, ..] => Err(bad(&format!("status code {code}"))),
        [] => Err(bad("no integers")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uris_parse_or_say_why_not() {
        let m = MasterAddress::parse("http://127.0.0.1:11311/").expect("valid");
        assert_eq!((m.host.as_str(), m.port), ("127.0.0.1", 11311));
        assert_eq!(
            MasterAddress::parse("http://localhost:1").map(|m| m.port),
            Ok(1)
        );
        for bad in [
            "127.0.0.1:11311",
            "http://127.0.0.1",
            "http://:11311",
            "http://h:x",
            "http://h:1/a",
        ] {
            assert!(
                matches!(
                    MasterAddress::parse(bad),
                    Err(RosError::InvalidMasterUri { .. })
                ),
                "{bad}"
            );
        }
    }

    #[test]
    fn pid_replies_parse() {
        let ok = "HTTP/1.0 200 OK\r\nServer: BaseHTTP/0.6 Python/3.11.2\r\nContent-type: text/xml\r\n\r\n\
            <?xml version='1.0'?>\n<methodResponse>\n<params>\n<param>\n<value><array><data>\n\
            <value><int>1</int></value>\n<value><string></string></value>\n<value><int>4242</int></value>\n\
            </data></array></value>\n</param>\n</params>\n</methodResponse>\n";
        assert_eq!(parse_pid_reply(ok), Ok(4242));
        let i4 = ok.replace("<int>", "<i4>").replace("</int>", "</i4>");
        assert_eq!(parse_pid_reply(&i4), Ok(4242));
        let failed = ok.replace("<int>1</int>", "<int>-1</int>");
        assert!(parse_pid_reply(&failed).is_err());
        assert!(parse_pid_reply("HTTP/1.0 500 Oops\r\n\r\n").is_err());
        assert!(parse_pid_reply("garbage").is_err());
    }

    #[tokio::test]
    async fn refused_and_hung_masters_are_told_apart() {
        // A port that was just free: refused.
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        let port = listener.local_addr().expect("addr").port();
        drop(listener);
        let master = MasterAddress::parse(&format!("http://127.0.0.1:{port}")).expect("uri");
        let refused = master_pid(&master, "/t", Duration::from_secs(2)).await;
        assert_eq!(
            refused,
            Err(ProbeError::Connect("connection refused".into()))
        );
        // A listener that accepts and never answers: timed out, connected.
        let hung = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let port = hung.local_addr().expect("addr").port();
        let master = MasterAddress::parse(&format!("http://127.0.0.1:{port}")).expect("uri");
        let t0 = std::time::Instant::now();
        let result = master_pid(&master, "/t", Duration::from_millis(300)).await;
        assert_eq!(result, Err(ProbeError::TimedOut { connected: true }));
        assert!(t0.elapsed() < Duration::from_secs(2));
        drop(hung);
    }
}
