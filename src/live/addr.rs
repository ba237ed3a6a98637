//! Where `--foxglove` listens: `host:port`, as the user wrote it.

use std::net::{SocketAddr, ToSocketAddrs};

/// `--foxglove` given without a value: loopback, Foxglove's usual port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// A host (a name, an IPv4 address, or an IPv6 address in brackets) and a port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ListenAddr {
    /// As written (brackets kept): what the listener is bound to.
    pub host: String,
    /// 0: any free port (the one taken is printed).
    pub port: u16,
}

impl ListenAddr {
    /// `text` as `host:port`; the error says what is wrong with it.
    pub fn parse(text: &str) -> Result<Self, String> {
        let shape = "not an address (host:port, e.g. 127.0.0.1:8765 or [::1]:8765)";
        let (host, port) = text.rsplit_once(':').ok_or(shape)?;
        let port: u16 = port.parse().map_err(|_| shape)?;
        let inner = match host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            Some(v6) if v6.parse::<std::net::Ipv6Addr>().is_ok() => v6,
            Some(_) => return Err(shape.into()),
            None => host,
        };
        let name_like = |c: char| c.is_ascii_alphanumeric() || c == '.' || c == '-';
        if inner.is_empty() || (inner == host && !host.chars().all(name_like)) {
            return Err(shape.into());
        }
        Ok(Self {
            host: host.to_string(),
            port,
        })
    }

    /// Whether every address the host names is a loopback one (a name that
    /// resolves to nothing counts as not loopback; binding will say why).
    pub fn is_loopback(&self) -> bool {
        let addrs: Vec<SocketAddr> = match (self.host_unbracketed(), self.port).to_socket_addrs() {
            Ok(a) => a.collect(),
            Err(_) => return false,
        };
        !addrs.is_empty() && addrs.iter().all(|a| a.ip().is_loopback())
    }

    fn host_unbracketed(&self) -> &str {
        self.host
            .strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .unwrap_or(&self.host)
    }
}

impl std::fmt::Display for ListenAddr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.host, self.port)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_host_and_port() {
        let a = ListenAddr::parse(DEFAULT_ADDR).unwrap();
        assert_eq!((a.host.as_str(), a.port), ("127.0.0.1", 8765));
        assert!(a.is_loopback());
        let v6 = ListenAddr::parse("[::1]:9000").unwrap();
        assert_eq!((v6.host.as_str(), v6.port), ("[::1]", 9000));
        assert!(v6.is_loopback());
        assert_eq!(v6.to_string(), "[::1]:9000");
        assert!(ListenAddr::parse("localhost:0").unwrap().is_loopback());
        assert!(!ListenAddr::parse("0.0.0.0:8765").unwrap().is_loopback());
        assert!(!ListenAddr::parse("192.168.1.20:8765").unwrap().is_loopback());
        for bad in [
            "not-an-address",
            "127.0.0.1",
            "127.0.0.1:",
            ":8765",
            "127.0.0.1:65536",
            "127.0.0.1:-1",
            "::1:8765",
            "[nope]:8765",
            "a b:1",
            "ws://127.0.0.1:8765",
        ] {
            assert!(ListenAddr::parse(bad).is_err(), "{bad}");
        }
    }
}
