//! A system across hosts: `hosts.toml` (which robots' agents run on which other host, where
//! the supervisor's gateway listens) and the Zenoh endpoints the gateways take.
//!
//! ```toml
//! host = "a"                      # the supervisor's host (its gateway's name)
//! listen = "tcp/10.77.0.1:7447"   # where its gateway listens; the others connect here
//! [[remote]]
//! name = "b"
//! robots = [3, 4]
//! ```

use crate::remote::plain_word;
use formation::experiment::{parse_toml, ConfigError};
use serde::Deserialize;

/// Largest hosts.toml read.
pub const MAX_HOSTS_BYTES: u64 = 64 * 1024;

/// A Zenoh endpoint the gateways take: `tcp/ADDRESS:PORT` (the one transport built in).
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let rest = e
        .strip_prefix("tcp/")
        .ok_or_else(|| format!("`{e}`: expected tcp/ADDRESS:PORT"))?;
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("`{e}`: no :PORT"))?;
    if host.is_empty() || !port.parse::<u16>().is_ok_and(|p| p > 0) {
        return Err(format!(
            "`{e}`: expected tcp/ADDRESS:PORT with a port of 1-65535"
        ));
    }
    Ok(())
}

fn default_host() -> String {
    "main".into()
}

/// A hosts.toml: the supervisor's host, where its gateway listens, and the other hosts.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HostsFile {
    /// the supervisor's host
    #[serde(default = "default_host")]
    pub host: String,
    /// where the supervisor's gateway listens
    pub listen: String,
    /// the other hosts (at least one), each with the robots whose agents run there
    pub remote: Vec<RemoteHost>,
}

/// A host other than the supervisor's (a `[[remote]]`) and the robots whose agents run there.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RemoteHost {
    /// its name: 1 to 64 letters, digits, '-', '_' or '.'; one per host
    pub name: String,
    /// the robots whose agents run there
    pub robots: Vec<usize>,
}

fn bad<T>(key: String, reason: String) -> Result<T, ConfigError> {
    Err(ConfigError { key, reason })
}

impl HostsFile {
    /// Reads and checks a hosts file for a system of n robots; errors name the file and key.
    pub fn load(path: &std::path::Path, n: usize) -> Result<HostsFile, String> {
        let at = path.display();
        let text = crate::read_config_file(path, MAX_HOSTS_BYTES, "hosts.toml")
            .map_err(|why| format!("{at}: {why}"))?;
        HostsFile::parse(&text, n).map_err(|e| format!("{at}: {e}"))
    }

    /// Parses and checks a hosts file's text for a system of n robots; errors name the key.
    pub fn parse(text: &str, n: usize) -> Result<HostsFile, ConfigError> {
        let f: HostsFile = parse_toml(text)?;
        f.validate(n)?;
        Ok(f)
    }

    fn validate(&self, n: usize) -> Result<(), ConfigError> {
        let name_rule = "use 1 to 64 letters, digits, '-', '_' or '.'";
        if !plain_word(&self.host) {
            return bad("host".into(), name_rule.into());
        }
        check_endpoint(&self.listen).or_else(|why| bad("listen".into(), why))?;
        if self.remote.is_empty() {
            return bad(
                "remote".into(),
                "at least one [[remote]] host is needed".into(),
            );
        }
        let mut seen = vec![None::<usize>; n + 1];
        for (h, r) in self.remote.iter().enumerate() {
            let key = |k: &str| format!("remote[{h}].{k}");
            let taken = r.name == self.host || self.remote[..h].iter().any(|o| o.name == r.name);
            if !plain_word(&r.name) || taken {
                return bad(
                    key("name"),
                    format!("`{}`: {name_rule}, one name per host", r.name),
                );
            }
            if r.robots.is_empty() {
                return bad(key("robots"), "at least one robot".into());
            }
            for &k in &r.robots {
                if !(1..=n).contains(&k) {
                    return bad(key("robots"), format!("robot {k}: robots are 1..={n}"));
                }
                if let Some(o) = seen[k].replace(h) {
                    return bad(key("robots"), format!("robot {k} is already remote[{o}]'s"));
                }
            }
        }
        Ok(())
    }

    /// The host robot k's agent runs on, if not the supervisor's.
    pub fn remote_host_of(&self, k: usize) -> Option<&str> {
        self.remote
            .iter()
            .find(|r| r.robots.contains(&k))
            .map(|r| r.name.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "host = \"a\"\nlisten = \"tcp/10.0.0.1:7447\"\n\
                        [[remote]]\nname = \"b\"\nrobots = [3, 4]\n";

    #[test]
    fn a_good_file_says_where_each_robot_runs() {
        let f = HostsFile::parse(GOOD, 4).unwrap();
        let hosts: Vec<_> = (1..=4).map(|k| f.remote_host_of(k)).collect();
        assert_eq!(hosts, [None, None, Some("b"), Some("b")]);
    }

    /// Each bad file's error names its key.
    #[test]
    fn bad_files_name_the_key() {
        let key = |text: &str, n| HostsFile::parse(text, n).unwrap_err().key;
        assert_eq!(key(GOOD, 3), "remote[0].robots"); // robot 4 of 3
        assert_eq!(key(&GOOD.replace("7447", "0"), 4), "listen");
        assert_eq!(key(&GOOD.replace("tcp/", "udp/"), 4), "listen");
        assert_eq!(key(&GOOD.replace("\"b\"", "\"a\""), 4), "remote[0].name");
        assert_eq!(key(&GOOD.replace("\"a\"", "\"a b\""), 4), "host");
        let twice = format!("{GOOD}[[remote]]\nname = \"c\"\nrobots = [4]\n");
        assert_eq!(key(&twice, 4), "remote[1].robots");
        assert_eq!(key(&GOOD.replace("robots", "robot"), 4), "remote[0].robot");
    }

    #[test]
    fn endpoints_are_checked() {
        assert!(check_endpoint("tcp/10.0.0.1:7447").is_ok());
        assert!(check_endpoint("tcp/[::1]:7447").is_ok());
        for e in [
            "udp/10.0.0.1:7447",
            "tcp/10.0.0.1",
            "tcp/:7447",
            "tcp/h:99999",
            "tcp/h:0",
        ] {
            assert!(check_endpoint(e).is_err(), "{e}");
        }
    }
}
