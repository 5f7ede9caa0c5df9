//! Who the client is: the TCP peer, or, when the peer is one of `--trusted-proxies`, the address
//! the proxies forwarded (`X-Forwarded-For`, or `Forwarded` with `--forwarded-header forwarded`).
//! Owns the CIDR list and the header parsing; a header from any other peer is ignored.

use std::net::IpAddr;
use std::sync::Arc;

use axum::http::HeaderMap;

use crate::telemetry::METRICS;

/// One address range, `10.0.0.0/8` or a single address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Cidr {
    net: IpAddr,
    prefix: u8,
}

impl Cidr {
    fn parse(text: &str) -> Result<Self, String> {
        let (addr, prefix) = match text.split_once('/') {
            Some((a, p)) => (a, Some(p)),
            None => (text, None),
        };
        let net: IpAddr = addr.parse().map_err(|_| {
            format!("--trusted-proxies: {text:?} is not an address or CIDR (e.g. 10.0.0.0/8, 127.0.0.1, fd00::/8)")
        })?;
        let net = net.to_canonical();
        let max = if net.is_ipv4() { 32 } else { 128 };
        let prefix = match prefix {
            None => max,
            Some(p) => p.parse::<u8>().ok().filter(|p| *p <= max).ok_or_else(|| {
                format!("--trusted-proxies: the prefix of {text:?} must be 0-{max}")
            })?,
        };
        Ok(Self { net, prefix })
    }

    fn contains(&self, ip: IpAddr) -> bool {
        match (self.net, ip.to_canonical()) {
            (IpAddr::V4(n), IpAddr::V4(a)) => {
                let mask = u32::MAX
                    .checked_shl(32 - u32::from(self.prefix))
                    .unwrap_or(0);
                u32::from(n) & mask == u32::from(a) & mask
            }
            (IpAddr::V6(n), IpAddr::V6(a)) => {
                let mask = u128::MAX
                    .checked_shl(128 - u32::from(self.prefix))
                    .unwrap_or(0);
                u128::from(n) & mask == u128::from(a) & mask
            }
            _ => false,
        }
    }
}

/// Which header the trusted proxies write (the other is ignored: a client could have sent it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ForwardedHeader {
    /// `X-Forwarded-For: client, proxy1, …` (HAProxy's `option forwardfor`, nginx, most
    /// ingress controllers and cloud load balancers).
    #[default]
    XForwardedFor,
    /// RFC 7239 `Forwarded: for=client, for=proxy1` (HAProxy's `option forwarded`).
    Forwarded,
}

/// The proxies whose forwarded client address is believed; empty: only the TCP peer counts.
#[derive(Debug, Clone, Default)]
pub struct TrustedProxies {
    ranges: Arc<Vec<Cidr>>,
    header: ForwardedHeader,
}

impl TrustedProxies {
    /// Parses addresses and CIDRs separated by commas or spaces.
    pub fn parse(list: &str, header: ForwardedHeader) -> Result<Self, String> {
        let ranges = list
            .split([',', ' '])
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(Cidr::parse)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            ranges: Arc::new(ranges),
            header,
        })
    }

    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    fn trusts(&self, ip: IpAddr) -> bool {
        self.ranges.iter().any(|c| c.contains(ip))
    }

    /// The client of a request that came from `peer`: the peer itself unless it is a trusted
    /// proxy; then, walking the forwarded chain from the nearest hop back, the first address
    /// that is not a trusted proxy (what a client wrote further left is not believed). A hop
    /// that is not an address (`unknown`, an obfuscated name) ends the walk at the proxy that
    /// wrote it.
    pub fn client(&self, peer: IpAddr, headers: &HeaderMap) -> IpAddr {
        let peer = peer.to_canonical();
        let name = match self.header {
            ForwardedHeader::XForwardedFor => "x-forwarded-for",
            ForwardedHeader::Forwarded => "forwarded",
        };
        let values = headers.get_all(name);
        if !self.trusts(peer) {
            if values.iter().next().is_some() {
                METRICS.forwarded_ignored.inc();
            }
            return peer;
        }
        let hops: Vec<&str> = values
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .collect();
        let mut client = peer;
        for hop in hops.iter().rev() {
            let addr = match self.header {
                ForwardedHeader::XForwardedFor => hop_address(hop),
                ForwardedHeader::Forwarded => forwarded_for(hop).and_then(hop_address),
            };
            let Some(addr) = addr else {
                return client;
            };
            client = addr;
            if !self.trusts(addr) {
                return addr;
            }
        }
        client
    }
}

/// The `for=` parameter of one `Forwarded` element.
fn forwarded_for(element: &str) -> Option<&str> {
    element.split(';').find_map(|pair| {
        let (k, v) = pair.split_once('=')?;
        k.trim().eq_ignore_ascii_case("for").then_some(v.trim())
    })
}

/// An address written by a proxy: `192.0.2.1`, `192.0.2.1:4711`, `2001:db8::1`,
/// `[2001:db8::1]:4711`, optionally in double quotes.
fn hop_address(hop: &str) -> Option<IpAddr> {
    let hop = hop.trim().trim_matches('"');
    if let Ok(ip) = hop.parse::<IpAddr>() {
        return Some(ip.to_canonical());
    }
    if let Some(rest) = hop.strip_prefix('[') {
        return rest.split(']').next()?.parse::<IpAddr>().ok();
    }
    let (addr, port) = hop.rsplit_once(':')?;
    port.parse::<u16>().ok()?;
    addr.parse::<std::net::Ipv4Addr>().ok().map(IpAddr::V4)
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(name: &'static str, values: &[&'static str]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for v in values {
            h.append(name, HeaderValue::from_static(v));
        }
        h
    }

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    #[test]
    fn ranges_parse_and_match_v4_v6_and_mapped_addresses() {
        let t =
            TrustedProxies::parse("10.0.0.0/8, 127.0.0.1 fd00::/8", Default::default()).unwrap();
        assert!(t.trusts(ip("10.200.3.4")));
        assert!(!t.trusts(ip("11.0.0.1")));
        assert!(t.trusts(ip("127.0.0.1")));
        assert!(t.trusts(ip("::ffff:127.0.0.1")), "a v4 peer on a v6 socket");
        assert!(!t.trusts(ip("127.0.0.2")));
        assert!(t.trusts(ip("fd12::1")));
        assert!(!t.trusts(ip("fe80::1")));
        assert!(TrustedProxies::parse("0.0.0.0/0", Default::default())
            .unwrap()
            .trusts(ip("8.8.8.8")));
        for bad in ["10.0.0.0/33", "proxy.local", "10.0.0/8", "::/129"] {
            let e = TrustedProxies::parse(bad, Default::default()).unwrap_err();
            assert!(e.contains("--trusted-proxies"), "{e}");
        }
    }

    #[test]
    fn the_client_is_the_first_untrusted_hop_from_the_right() {
        let t = TrustedProxies::parse("10.0.0.0/8", ForwardedHeader::XForwardedFor).unwrap();
        let peer = ip("10.0.0.5");
        // One proxy: the address it appended.
        let h = headers("x-forwarded-for", &["192.0.2.7"]);
        assert_eq!(t.client(peer, &h), ip("192.0.2.7"));
        // A client that forges the header: the proxy appends the real address; the forged one
        // on the left is not believed.
        let h = headers("x-forwarded-for", &["6.6.6.6, 192.0.2.7"]);
        assert_eq!(t.client(peer, &h), ip("192.0.2.7"));
        // Two trusted hops, over two header lines, ports and brackets.
        let h = headers("x-forwarded-for", &["192.0.2.7:5120", "10.1.1.1"]);
        assert_eq!(t.client(peer, &h), ip("192.0.2.7"));
        let h = headers("x-forwarded-for", &["[2001:db8::9]:80"]);
        assert_eq!(t.client(peer, &h), ip("2001:db8::9"));
        // Garbage ends the walk at the proxy that wrote it.
        let h = headers("x-forwarded-for", &["unknown, 10.1.1.1"]);
        assert_eq!(t.client(peer, &h), ip("10.1.1.1"));
        // No header: the proxy itself.
        assert_eq!(t.client(peer, &HeaderMap::new()), peer);
        // From a peer that is not trusted, the header is ignored.
        let h = headers("x-forwarded-for", &["192.0.2.7"]);
        assert_eq!(t.client(ip("198.51.100.1"), &h), ip("198.51.100.1"));
        // With no trusted proxies at all, likewise.
        assert_eq!(
            TrustedProxies::default().client(peer, &h),
            peer,
            "no --trusted-proxies: the peer"
        );
    }

    #[test]
    fn forwarded_is_read_only_when_the_proxies_write_it() {
        let h = headers(
            "forwarded",
            &["for=6.6.6.6, for=\"[2001:db8:cafe::17]:4711\";proto=https;by=10.0.0.5"],
        );
        let peer = ip("10.0.0.5");
        let fwd = TrustedProxies::parse("10.0.0.0/8", ForwardedHeader::Forwarded).unwrap();
        assert_eq!(fwd.client(peer, &h), ip("2001:db8:cafe::17"));
        let h2 = headers("forwarded", &["For=192.0.2.60;proto=http"]);
        assert_eq!(fwd.client(peer, &h2), ip("192.0.2.60"));
        // The proxies write X-Forwarded-For: a Forwarded the client sent is not believed.
        let xff = TrustedProxies::parse("10.0.0.0/8", ForwardedHeader::XForwardedFor).unwrap();
        assert_eq!(xff.client(peer, &h), peer);
    }
}
