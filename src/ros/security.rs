//! DDS Security for the node: authentication, access control and encryption
//! through RustDDS's builtin plugins (ros2-client's `security` feature), configured
//! from an enclave of an SROS2 keystore, as rcl finds one.
//!
//! An enclave is a folder of six files, the names SROS2 writes and
//! rmw_dds_common reads ([`ENCLAVE_FILES`]): the identity CA, the participant's
//! certificate and private key, the permissions CA, the signed governance and the
//! signed permissions. It is chosen
//!
//! - by `--security-enclave DIR` (`serve`, `replay --publish`): that folder, which
//!   must be complete; or
//! - by the environment, as rcl reads it: with `ROS_SECURITY_ENABLE=true`, the
//!   enclave `ROS_SECURITY_ENCLAVE_OVERRIDE` (default `/`, rcl's) of the keystore
//!   `ROS_SECURITY_KEYSTORE`, that is `KEYSTORE/enclaves/NAME`. An incomplete one
//!   is an error under `ROS_SECURITY_STRATEGY=Enforce`; under `Permissive` (rcl's
//!   default) the node runs without security and says so.
//!
//! The files are checked before the participant is made, so a missing one is
//! named rather than reported as a DDS error. The private key must be PEM
//! PKCS#8 without a password (as SROS2 writes it): RustDDS 0.15 does not decrypt
//! keys. `tests/interop/make_keystore.sh` makes a keystore for tests with openssl.

use std::path::{Path, PathBuf};

/// The files of an enclave, as SROS2 names them.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// An enclave: the folder of a participant's security files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Enclave {
    /// The folder.
    pub dir: PathBuf,
}

impl Enclave {
    /// The enclave in `dir`, once each of its files is a readable, non-empty file.
    pub fn open(dir: &Path) -> Result<Enclave, String> {
        if !dir.is_dir() {
            return Err(format!(
                "DDS Security enclave {}: not a folder",
                dir.display()
            ));
        }
        let mut wrong = Vec::new();
        for f in ENCLAVE_FILES {
            let p = dir.join(f);
            match std::fs::metadata(&p) {
                Ok(m) if m.is_file() && m.len() > 0 => {
                    if let Err(e) = std::fs::File::open(&p) {
                        wrong.push(format!("{f} ({e})"));
                    }
                }
                Ok(m) if m.is_file() => wrong.push(format!("{f} (empty)")),
                Ok(_) => wrong.push(format!("{f} (not a file)")),
                Err(_) => wrong.push(format!("{f} (missing)")),
            }
        }
        if !wrong.is_empty() {
            return Err(format!(
                "DDS Security enclave {}: {} (an enclave holds {})",
                dir.display(),
                wrong.join(", "),
                ENCLAVE_FILES.join(", ")
            ));
        }
        Ok(Enclave {
            dir: dir.to_path_buf(),
        })
    }

    /// ros2-client's options for a context secured by this enclave.
    pub fn config_files(&self) -> ros2_client::dds::rustdds::DomainParticipantSecurityConfigFiles {
        // SROS2's keys are not encrypted, and RustDDS 0.15 reads no password.
        ros2_client::dds::rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
            &self.dir,
            String::new(),
        )
    }
}

/// The enclave to use, from `--security-enclave` (`flag`) or the ROS 2 security
/// variables read through `env`; `None`: no security. `Err` names what is wrong.
/// A warning to print comes with a permissive fallback.
pub fn resolve(
    flag: Option<&Path>,
    env: impl Fn(&str) -> Option<String>,
) -> Result<(Option<Enclave>, Option<String>), String> {
    if let Some(dir) = flag {
        return Enclave::open(dir).map(|e| (Some(e), None));
    }
    if env("ROS_SECURITY_ENABLE").as_deref() != Some("true") {
        return Ok((None, None));
    }
    let strategy = env("ROS_SECURITY_STRATEGY").unwrap_or_default();
    let enforce = match strategy.as_str() {
        "Enforce" => true,
        "" | "Permissive" => false,
        s => {
            return Err(format!(
                "ROS_SECURITY_STRATEGY={s}: expected Enforce or Permissive"
            ))
        }
    };
    let found = match env("ROS_SECURITY_KEYSTORE").filter(|k| !k.is_empty()) {
        None => Err("ROS_SECURITY_ENABLE=true but ROS_SECURITY_KEYSTORE is not set".to_string()),
        Some(ks) => {
            let name = env("ROS_SECURITY_ENCLAVE_OVERRIDE")
                .filter(|n| !n.is_empty())
                .unwrap_or_else(|| "/".into());
            if !name.starts_with('/') || name.split('/').any(|p| p == "..") {
                return Err(format!(
                    "ROS_SECURITY_ENCLAVE_OVERRIDE={name}: an enclave name is absolute (/palpate) and has no '..'"
                ));
            }
            let dir = Path::new(&ks)
                .join("enclaves")
                .join(name.trim_start_matches('/'));
            Enclave::open(&dir)
        }
    };
    match found {
        Ok(e) => Ok((Some(e), None)),
        Err(e) if enforce => Err(format!("{e} (ROS_SECURITY_STRATEGY=Enforce)")),
        Err(e) => Ok((
            None,
            Some(format!(
                "{e}: running WITHOUT DDS Security (ROS_SECURITY_STRATEGY={}; Enforce makes this an error)",
                if strategy.is_empty() { "Permissive, the default" } else { "Permissive" }
            )),
        )),
    }
}

/// [`resolve`] from the process environment.
pub fn resolve_from_env(flag: Option<&Path>) -> Result<(Option<Enclave>, Option<String>), String> {
    resolve(flag, |k| std::env::var(k).ok())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn enclave_in(dir: &Path) -> PathBuf {
        let e = dir.join("enclaves").join("palpate");
        std::fs::create_dir_all(&e).unwrap();
        for f in ENCLAVE_FILES {
            std::fs::write(e.join(f), "x").unwrap();
        }
        e
    }

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn no_flag_and_no_variables_is_no_security() {
        assert_eq!(resolve(None, env(&[])).unwrap(), (None, None));
        // rcl enables security only for the exact value "true".
        let e = env(&[
            ("ROS_SECURITY_ENABLE", "1"),
            ("ROS_SECURITY_KEYSTORE", "/x"),
        ]);
        assert_eq!(resolve(None, e).unwrap(), (None, None));
    }

    #[test]
    fn the_keystore_and_override_name_the_enclave_folder() {
        let d = tempfile::tempdir().unwrap();
        let want = enclave_in(d.path());
        let ks = d.path().to_str().unwrap();
        let e = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", ks),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/palpate"),
        ]);
        let (got, warn) = resolve(None, e).unwrap();
        assert_eq!(got.unwrap().dir, want);
        assert!(warn.is_none());
    }

    #[test]
    fn a_missing_file_is_named_and_enforce_makes_it_an_error() {
        let d = tempfile::tempdir().unwrap();
        let dir = enclave_in(d.path());
        std::fs::remove_file(dir.join("permissions.p7s")).unwrap();
        std::fs::write(dir.join("key.pem"), "").unwrap();
        let err = resolve(Some(&dir), env(&[])).unwrap_err();
        assert!(err.contains("permissions.p7s (missing)"), "{err}");
        assert!(err.contains("key.pem (empty)"), "{err}");
        let ks = d.path().to_str().unwrap();
        let vars = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", ks),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/palpate"),
        ];
        let mut enforce = vars.to_vec();
        enforce.push(("ROS_SECURITY_STRATEGY", "Enforce"));
        let err = resolve(None, env(&enforce)).unwrap_err();
        assert!(
            err.contains("permissions.p7s (missing)") && err.contains("Enforce"),
            "{err}"
        );
        // Permissive (the default): no security, and a warning that says so.
        let (got, warn) = resolve(None, env(&vars)).unwrap();
        assert!(got.is_none());
        assert!(warn.unwrap().contains("WITHOUT DDS Security"));
    }

    #[test]
    fn a_wrong_strategy_or_enclave_name_is_an_error() {
        let e = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "enforce"),
        ]);
        assert!(resolve(None, e)
            .unwrap_err()
            .contains("Enforce or Permissive"));
        let e = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", "/ks"),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/../../etc"),
        ]);
        assert!(resolve(None, e).unwrap_err().contains("'..'"));
        let e = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
        ]);
        assert!(resolve(None, e)
            .unwrap_err()
            .contains("ROS_SECURITY_KEYSTORE"));
    }

    #[test]
    fn a_flag_to_a_file_is_not_an_enclave() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("f");
        std::fs::write(&f, "x").unwrap();
        assert!(resolve(Some(&f), env(&[]))
            .unwrap_err()
            .contains("not a folder"));
    }
}
