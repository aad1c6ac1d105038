//! `cfm healthcheck [--url URL] [--timeout SECONDS]`: exits 0 when `GET URL` answers 200.
//!
//! The container's HEALTHCHECK runs this instead of curl, so the runtime image needs no HTTP
//! client. Plain `http://host:port/path` only (the service listens on plain HTTP behind the
//! orchestrator's proxy).

use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// URL to probe.
    #[arg(long, env = "CFM_HEALTHCHECK_URL", default_value = "http://127.0.0.1:8080/healthz")]
    url: String,
    /// Seconds allowed for connecting and for the answer.
    #[arg(long, default_value_t = 3.0)]
    timeout: f64,
}

/// Splits `http://host[:port][/path]` into (host, port, path).
fn split_url(url: &str) -> Result<(String, u16, String), String> {
    let rest = url
        .strip_prefix("http://")
        .ok_or_else(|| format!("--url {url:?}: only http:// URLs are supported"))?;
    let (authority, path) = match rest.find('/') {
        Some(i) => (&rest[..i], &rest[i..]),
        None => (rest, "/"),
    };
    let (host, port) = match authority.rsplit_once(':') {
        Some((h, p)) if !h.ends_with(']') || h.starts_with('[') => {
            let port = p.parse::<u16>().map_err(|_| format!("--url {url:?}: bad port {p:?}"))?;
            (h.trim_start_matches('[').trim_end_matches(']').to_string(), port)
        }
        _ => (authority.to_string(), 80),
    };
    if host.is_empty() {
        return Err(format!("--url {url:?}: no host"));
    }
    Ok((host, port, path.to_string()))
}

pub fn run(args: Args) -> Result<(), String> {
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return Err(format!("--timeout {}: must be a positive number of seconds", args.timeout));
    }
    let timeout = Duration::from_secs_f64(args.timeout);
    let (host, port, path) = split_url(&args.url)?;
    let addr = (host.as_str(), port)
        .to_socket_addrs()
        .map_err(|e| format!("{}: {e}", args.url))?
        .next()
        .ok_or_else(|| format!("{}: host did not resolve", args.url))?;
    let mut stream =
        TcpStream::connect_timeout(&addr, timeout).map_err(|e| format!("{}: {e}", args.url))?;
    stream.set_read_timeout(Some(timeout)).map_err(|e| e.to_string())?;
    stream.set_write_timeout(Some(timeout)).map_err(|e| e.to_string())?;
    let request = format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).map_err(|e| format!("{}: {e}", args.url))?;
    let mut head = Vec::new();
    let mut buf = [0u8; 512];
    // The status line is all we need.
    while !head.windows(2).any(|w| w == b"\r\n") && head.len() < 4096 {
        let n = stream.read(&mut buf).map_err(|e| format!("{}: {e}", args.url))?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    let line = String::from_utf8_lossy(&head);
    let status = line.split_whitespace().nth(1).unwrap_or("");
    if status == "200" {
        println!("ok");
        Ok(())
    } else {
        Err(format!("{} answered {:?}", args.url, line.lines().next().unwrap_or("nothing")))
    }
}

#[cfg(test)]
mod tests {
    use super::split_url;

    #[test]
    fn urls_split() {
        assert_eq!(
            split_url("http://127.0.0.1:8080/healthz").unwrap(),
            ("127.0.0.1".into(), 8080, "/healthz".into())
        );
        assert_eq!(split_url("http://localhost").unwrap(), ("localhost".into(), 80, "/".into()));
        assert_eq!(split_url("http://[::1]:9/x").unwrap(), ("::1".into(), 9, "/x".into()));
        assert!(split_url("https://a/b").is_err());
        assert!(split_url("http://a:x/").is_err());
        assert!(split_url("http:///").is_err());
    }
}
