//! CURVE keys: the server's key pair on disk, and a server's public key for clients.
//!
//! The files are the certificates CZMQ's `zcert` and pyzmq's `zmq.auth` write and read
//! (ZPL text with Z85 keys): `server.key` is the public one, to hand to clients;
//! `server.key_secret` holds both keys, is created with mode 0600 and must stay private
//! (loading refuses one that group or others may read, as ssh does). A key file may also
//! be one bare 40-character Z85 line. The libzmq this workspace links is built with
//! libsodium (crates/zmq-curve), so [`available`] is true.
//!
//! Without more, any client that knows the server's public key gets in. With an
//! allow-list (`serve --curve-clients DIR`: the clients' public certificates, `*.key`)
//! the [`Zap`] handler admits only those clients' keys, and each client then connects
//! with its own key pair (`keygen DIR --name NAME`, `client_key=` in Python,
//! `cpggym-ga --client-key`).

use anyhow::{bail, Context};
use std::fmt;
use std::path::{Path, PathBuf};

/// The public certificate's file name inside a key directory.
pub const PUBLIC_FILE: &str = "server.key";
/// The secret certificate's file name inside a key directory (mode 0600).
pub const SECRET_FILE: &str = "server.key_secret";

/// Whether the linked libzmq can do CURVE.
pub fn available() -> bool {
    zmq::has("curve").unwrap_or(false)
}

/// A CURVE key pair (binary, 32 bytes each).
#[derive(Clone, PartialEq, Eq)]
pub struct KeyPair {
    /// The key clients name as the server key.
    pub public: [u8; 32],
    /// Never printed: `Debug` shows only the public key.
    pub secret: [u8; 32],
}

impl fmt::Debug for KeyPair {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("KeyPair").field("public", &z85(&self.public)).field("secret", &"…").finish()
    }
}

impl KeyPair {
    /// A fresh key pair from libzmq (libsodium's random source).
    pub fn generate() -> anyhow::Result<Self> {
        if !available() {
            bail!("this build's libzmq has no CURVE (built without libsodium)");
        }
        let pair = zmq::CurveKeyPair::new().map_err(|e| anyhow::anyhow!("generating a CURVE key pair: {e}"))?;
        Ok(Self { public: pair.public_key, secret: pair.secret_key })
    }

    /// The public key as Z85 text.
    pub fn public_z85(&self) -> String {
        z85(&self.public)
    }
}

/// Z85 text of a 32-byte key (always 40 characters).
pub fn z85(key: &[u8; 32]) -> String {
    // 32 is a multiple of 4, the only way encoding can fail.
    zmq::z85_encode(key).unwrap_or_default()
}

/// The Z85 alphabet (ZeroMQ RFC 32): libzmq's decoder does not check it.
const Z85_CHARS: &str = "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#";

/// A 32-byte key from its 40 Z85 characters.
pub fn parse_z85(text: &str) -> anyhow::Result<[u8; 32]> {
    let text = text.trim();
    if text.len() != 40 {
        bail!("a CURVE key is 40 Z85 characters, this is {}", text.chars().count());
    }
    if let Some(c) = text.chars().find(|c| !Z85_CHARS.contains(*c)) {
        bail!("{c:?} is not a Z85 character");
    }
    let bytes = zmq::z85_decode(text).map_err(|e| anyhow::anyhow!("decoding Z85: {e}"))?;
    bytes.try_into().map_err(|_| anyhow::anyhow!("a Z85 key did not decode to 32 bytes"))
}

/// A 32-byte CURVE key, public or secret.
type Key = [u8; 32];

/// The keys a certificate names: `public-key` and, in a secret one, `secret-key`. A file
/// that is one bare Z85 line counts as a public key.
fn parse_certificate(text: &str) -> anyhow::Result<(Option<Key>, Option<Key>)> {
    let (mut public, mut secret) = (None, None);
    let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).collect();
    for line in &lines {
        let Some((key, value)) = line.split_once('=') else { continue };
        let value = value.trim().trim_matches('"');
        match key.trim() {
            "public-key" => public = Some(parse_z85(value).context("its public-key")?),
            "secret-key" => secret = Some(parse_z85(value).context("its secret-key")?),
            _ => {}
        }
    }
    if public.is_none() && secret.is_none() {
        match lines.as_slice() {
            [one] => public = Some(parse_z85(one)?),
            _ => bail!("no `public-key = \"…\"` line and not one bare Z85 key"),
        }
    }
    Ok((public, secret))
}

/// A server's public key from a file: the `server.key` certificate that `keygen` writes,
/// another CZMQ/pyzmq certificate, or one bare Z85 line.
pub fn read_public_key(path: &Path) -> anyhow::Result<[u8; 32]> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading the CURVE key file {}", path.display()))?;
    let (public, _) = parse_certificate(&text).with_context(|| format!("the CURVE key file {}", path.display()))?;
    public.ok_or_else(|| anyhow::anyhow!("the CURVE key file {} has a secret key but no public-key", path.display()))
}

/// A server key given on a command line: a file's path or 40 Z85 characters.
pub fn server_key_arg(arg: &str) -> anyhow::Result<[u8; 32]> {
    let path = Path::new(arg);
    if path.exists() {
        return read_public_key(path);
    }
    parse_z85(arg).with_context(|| format!("--server-key {arg:?} is neither a key file nor a Z85 key"))
}

fn certificate(kind: &str, pair: &KeyPair, with_secret: bool) -> String {
    let mut s = format!(
        "#   ZeroMQ CURVE {kind} Certificate, written by cpggym-server keygen\n{}\nmetadata\ncurve\n    public-key = \"{}\"\n",
        if with_secret { "#   Keep this file private (mode 0600): it lets anyone act as this server.\n" } else { "#   Give this file to clients: cpggym.make(..., server_key=PATH), cpggym-ga --server-key PATH.\n" },
        pair.public_z85()
    );
    if with_secret {
        s.push_str(&format!("    secret-key = \"{}\"\n", z85(&pair.secret)));
    }
    s
}

/// Writes a new key pair into `dir` (created with mode 0700 if missing) as `NAME.key`
/// and `NAME.key_secret` ([`PUBLIC_FILE`] and [`SECRET_FILE`] for the name `server`).
/// Refuses to replace either: peers hold the old public key, and a lost secret key
/// cannot be had back.
pub fn generate_into(dir: &Path, name: &str) -> anyhow::Result<KeyPair> {
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        bail!("--name {name:?}: a key name is a plain file name (no slash, not starting with a dot)");
    }
    let pair = KeyPair::generate()?;
    let (public, secret) = (dir.join(format!("{name}.key")), dir.join(format!("{name}.key_secret")));
    for f in [&public, &secret] {
        if f.exists() {
            bail!("{} exists: keygen does not replace keys (clients hold the public one); remove it first or choose another directory", f.display());
        }
    }
    create_private_dir(dir)?;
    write_new(&secret, &certificate("**Secret**", &pair, true), 0o600)?;
    write_new(&public, &certificate("Public", &pair, false), 0o644)?;
    Ok(pair)
}

fn create_private_dir(dir: &Path) -> anyhow::Result<()> {
    if dir.is_dir() {
        return Ok(());
    }
    let mut b = std::fs::DirBuilder::new();
    b.recursive(true);
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut b, 0o700);
    b.create(dir).with_context(|| format!("creating the key directory {}", dir.display()))
}

/// Creates `path`, which must not exist, with `mode` from the start (no moment in which
/// a secret is readable by others).
fn write_new(path: &Path, text: &str, mode: u32) -> anyhow::Result<()> {
    use std::io::Write;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut o, mode);
    #[cfg(not(unix))]
    let _ = mode;
    let mut f = o.open(path).with_context(|| format!("creating {}", path.display()))?;
    f.write_all(text.as_bytes()).and_then(|_| f.sync_all()).with_context(|| format!("writing {}", path.display()))
}

/// A key pair from a secret certificate (`NAME.key_secret`), which must be private.
pub fn read_key_pair(path: &Path) -> anyhow::Result<KeyPair> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading the CURVE secret key file {}", path.display()))?;
    let (public, secret) = parse_certificate(&text).with_context(|| format!("the CURVE secret key file {}", path.display()))?;
    let (Some(public), Some(secret)) = (public, secret) else {
        bail!("the CURVE secret key file {} needs both a public-key and a secret-key line (is it the .key_secret file?)", path.display());
    };
    check_private(&path.to_path_buf())?;
    Ok(KeyPair { public, secret })
}

/// The allow-list of `serve --curve-clients PATH`: every `*.key` public certificate in
/// the directory PATH, or the one certificate PATH. Empty is an error: it would admit
/// nobody.
pub fn read_client_keys(path: &Path) -> anyhow::Result<Vec<[u8; 32]>> {
    let files: Vec<PathBuf> = if path.is_dir() {
        let mut v = Vec::new();
        for entry in std::fs::read_dir(path).with_context(|| format!("reading the client key directory {}", path.display()))? {
            let p = entry.with_context(|| format!("reading the client key directory {}", path.display()))?.path();
            if p.extension().is_some_and(|e| e == "key") {
                v.push(p);
            }
        }
        v.sort();
        v
    } else {
        vec![path.to_path_buf()]
    };
    let keys = files.iter().map(|f| read_public_key(f)).collect::<anyhow::Result<Vec<_>>>()?;
    if keys.is_empty() {
        bail!("--curve-clients {}: no *.key client certificates there (make one with `cpggym-server keygen DIR --name NAME`)", path.display());
    }
    Ok(keys)
}

/// The endpoint libzmq asks for ZAP decisions (RFC 27), in the socket's own context.
const ZAP_ENDPOINT: &str = "inproc://zeromq.zap.01";

/// The ZAP handler: admits a CURVE client only if its public key is on the allow-list.
/// It runs on a thread of its own, so the server's poll loop stays as it is; the
/// handshakes it answers take microseconds. Stops (and closes its socket, before the
/// context ends) when dropped.
pub struct Zap {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Zap {
    /// Binds the handler in `ctx` (before the CURVE socket binds, so that no handshake
    /// goes unchecked) and starts answering.
    pub fn start(ctx: &zmq::Context, allowed: Vec<[u8; 32]>, verbose: bool) -> anyhow::Result<Self> {
        let sock = ctx.socket(zmq::REP).map_err(|e| anyhow::anyhow!("ZAP socket: {e}"))?;
        sock.set_linger(0).map_err(|e| anyhow::anyhow!("ZAP socket: {e}"))?;
        sock.bind(ZAP_ENDPOINT).map_err(|e| anyhow::anyhow!("binding the ZAP handler at {ZAP_ENDPOINT}: {e}"))?;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("cpggym-zap".into())
            .spawn(move || {
                while !s.load(std::sync::atomic::Ordering::SeqCst) {
                    match sock.poll(zmq::POLLIN, 200) {
                        Ok(n) if n > 0 => {}
                        _ => continue,
                    }
                    let Ok(request) = sock.recv_multipart(zmq::DONTWAIT) else { continue };
                    let reply = zap_reply(&request, &allowed, verbose);
                    let _ = sock.send_multipart(reply, 0);
                }
            })
            .context("starting the ZAP thread")?;
        Ok(Self { stop, thread: Some(thread) })
    }
}

impl Drop for Zap {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The reply to one ZAP request: `[version, request id, status, text, user id, metadata]`.
/// A request is `[version, request id, domain, address, identity, mechanism, key…]`.
fn zap_reply(req: &[Vec<u8>], allowed: &[[u8; 32]], verbose: bool) -> Vec<Vec<u8>> {
    let id = req.get(1).cloned().unwrap_or_default();
    let answer = |code: &str, text: &str| vec![b"1.0".to_vec(), id.clone(), code.as_bytes().to_vec(), text.as_bytes().to_vec(), Vec::new(), Vec::new()];
    if req.len() < 6 || req[0] != b"1.0" {
        return answer("500", "malformed ZAP request");
    }
    let address = String::from_utf8_lossy(&req[3]).into_owned();
    if req[5] != b"CURVE" || req.len() < 7 {
        return answer("400", "only CURVE clients");
    }
    let key = &req[6];
    if allowed.iter().any(|k| k.as_slice() == key.as_slice()) {
        answer("200", "OK")
    } else {
        if verbose {
            let shown = <[u8; 32]>::try_from(key.as_slice()).map(|k| z85(&k)).unwrap_or_else(|_| "(not 32 bytes)".into());
            eprintln!("cpggym-server: refused CURVE client {shown} from {address}: not in --curve-clients");
        }
        answer("400", "client key not allowed")
    }
}

/// The server's key pair from `dir`'s [`SECRET_FILE`]. The [`PUBLIC_FILE`] beside it,
/// if there, must name the same public key (else clients would hold a key that fails).
pub fn load_dir(dir: &Path) -> anyhow::Result<KeyPair> {
    if !dir.is_dir() {
        bail!("--curve-keys {}: no such directory (create the keys with `cpggym-server keygen {}`)", dir.display(), dir.display());
    }
    let secret_file = dir.join(SECRET_FILE);
    let text = std::fs::read_to_string(&secret_file).with_context(|| format!("reading the CURVE secret key file {} (create it with `cpggym-server keygen {}`)", secret_file.display(), dir.display()))?;
    check_private(&secret_file)?;
    let (public, secret) = parse_certificate(&text).with_context(|| format!("the CURVE secret key file {}", secret_file.display()))?;
    let (Some(public), Some(secret)) = (public, secret) else {
        bail!("the CURVE secret key file {} needs both a public-key and a secret-key line", secret_file.display());
    };
    let public_file = dir.join(PUBLIC_FILE);
    if public_file.exists() && read_public_key(&public_file)? != public {
        bail!("{} and {} name different public keys: clients holding the first would be refused", public_file.display(), secret_file.display());
    }
    Ok(KeyPair { public, secret })
}

#[cfg(unix)]
fn check_private(path: &PathBuf) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(path).with_context(|| format!("reading {}", path.display()))?.permissions().mode();
    if mode & 0o077 != 0 {
        bail!("the CURVE secret key file {} may be read by others (mode {:o}): `chmod 600 {}`", path.display(), mode & 0o777, path.display());
    }
    Ok(())
}

#[cfg(not(unix))]
fn check_private(_: &PathBuf) -> anyhow::Result<()> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cpggym-curve-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn the_linked_libzmq_has_curve() {
        // The point of crates/zmq-curve and the links override in .cargo/config.toml:
        // zmq-sys on its own builds libzmq without libsodium, and this is then false.
        assert_eq!(zmq::has("curve"), Some(true));
        assert!(available());
    }

    #[test]
    fn keygen_writes_a_private_secret_and_loads_back_the_same_pair() {
        let d = scratch("keygen").join("keys");
        let pair = generate_into(&d, "server").unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode(&d.join(SECRET_FILE)), 0o600);
            assert_eq!(mode(&d), 0o700);
        }
        assert_eq!(load_dir(&d).unwrap(), pair);
        assert_eq!(read_public_key(&d.join(PUBLIC_FILE)).unwrap(), pair.public);
        assert!(!std::fs::read_to_string(d.join(PUBLIC_FILE)).unwrap().contains("secret-key"));
        assert!(!format!("{pair:?}").contains(&z85(&pair.secret)), "Debug must not print the secret key");
        let again = generate_into(&d, "server").unwrap_err().to_string();
        assert!(again.contains("exists"), "{again}");
        assert_eq!(load_dir(&d).unwrap(), pair, "a refused keygen left the keys alone");
    }

    #[test]
    fn bad_key_files_are_errors_that_name_the_file() {
        let d = scratch("bad");
        let missing = format!("{:#}", load_dir(&d).unwrap_err());
        assert!(missing.contains("no such directory") && missing.contains("keygen"), "{missing}");
        let pair = generate_into(&d, "server").unwrap();
        let secret = d.join(SECRET_FILE);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o644)).unwrap();
            let e = format!("{:#}", load_dir(&d).unwrap_err());
            assert!(e.contains("chmod 600") && e.contains(SECRET_FILE), "{e}");
            std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o600)).unwrap();
        }
        let text = std::fs::read_to_string(&secret).unwrap();
        std::fs::write(&secret, text.replace(&z85(&pair.secret), "not-a-key")).unwrap();
        let e = format!("{:#}", load_dir(&d).unwrap_err());
        assert!(e.contains(SECRET_FILE) && e.contains("secret-key"), "{e}");
        std::fs::write(&secret, b"\xff\xfe garbage").unwrap();
        let e = format!("{:#}", load_dir(&d).unwrap_err());
        assert!(e.contains(SECRET_FILE), "{e}");
        let other = KeyPair::generate().unwrap();
        std::fs::write(&secret, certificate("**Secret**", &other, true)).unwrap();
        let e = format!("{:#}", load_dir(&d).unwrap_err());
        assert!(e.contains("different public keys"), "{e}");
        let public = d.join(PUBLIC_FILE);
        std::fs::write(&public, "public-key = \"short\"\n").unwrap();
        let e = format!("{:#}", read_public_key(&public).unwrap_err());
        assert!(e.contains(PUBLIC_FILE) && e.contains("40 Z85"), "{e}");
        let e = format!("{:#}", read_public_key(&d.join("nope.key")).unwrap_err());
        assert!(e.contains("nope.key"), "{e}");
    }

    #[test]
    fn the_zap_handler_admits_listed_curve_keys_only() {
        let listed = KeyPair::generate().unwrap();
        let other = KeyPair::generate().unwrap();
        let req = |mech: &[u8], key: &[u8]| vec![b"1.0".to_vec(), b"7".to_vec(), b"cpggym".to_vec(), b"127.0.0.1".to_vec(), Vec::new(), mech.to_vec(), key.to_vec()];
        let status = |r: Vec<Vec<u8>>| (String::from_utf8(r[2].clone()).unwrap(), r[1].clone());
        assert_eq!(status(zap_reply(&req(b"CURVE", &listed.public), &[listed.public], false)), ("200".into(), b"7".to_vec()));
        assert_eq!(status(zap_reply(&req(b"CURVE", &other.public), &[listed.public], false)).0, "400");
        assert_eq!(status(zap_reply(&req(b"PLAIN", &listed.public), &[listed.public], false)).0, "400");
        assert_eq!(status(zap_reply(&[b"1.0".to_vec()], &[listed.public], false)).0, "500");
        assert_eq!(status(zap_reply(&req(b"CURVE", b"short"), &[listed.public], false)).0, "400");
    }

    #[test]
    fn client_allow_lists_read_every_key_file_and_refuse_an_empty_one() {
        let d = scratch("clients");
        let a = generate_into(&d, "alice").unwrap();
        let b = generate_into(&d, "bob").unwrap();
        assert_eq!(read_client_keys(&d).unwrap(), vec![a.public, b.public]);
        assert_eq!(read_client_keys(&d.join("bob.key")).unwrap(), vec![b.public]);
        assert_eq!(read_key_pair(&d.join("alice.key_secret")).unwrap(), a);
        let e = format!("{:#}", read_key_pair(&d.join("alice.key")).unwrap_err());
        assert!(e.contains("key_secret"), "{e}");
        let empty = scratch("clients-empty");
        std::fs::create_dir_all(&empty).unwrap();
        let e = format!("{:#}", read_client_keys(&empty).unwrap_err());
        assert!(e.contains("no *.key"), "{e}");
        assert!(generate_into(&d, "../x").is_err());
    }

    #[test]
    fn keys_parse_from_z85_bare_lines_and_certificates() {
        let pair = KeyPair::generate().unwrap();
        let text = pair.public_z85();
        assert_eq!(text.len(), 40);
        assert_eq!(parse_z85(&text).unwrap(), pair.public);
        assert_eq!(server_key_arg(&text).unwrap(), pair.public);
        let d = scratch("parse");
        std::fs::create_dir_all(&d).unwrap();
        let bare = d.join("bare.key");
        std::fs::write(&bare, format!("{text}\n")).unwrap();
        assert_eq!(server_key_arg(bare.to_str().unwrap()).unwrap(), pair.public);
        // A certificate as pyzmq's zmq.auth writes it (unquoted values are ZPL too).
        let zpl = d.join("pyzmq.key");
        std::fs::write(&zpl, format!("#   ****  Generated by pyzmq  ****\n\nmetadata\ncurve\n    public-key = {text}\n")).unwrap();
        assert_eq!(read_public_key(&zpl).unwrap(), pair.public);
        assert!(parse_z85(&text.replacen(&text[..1], "~", 1)).is_err(), "~ is not Z85");
        assert!(parse_z85("abc").is_err());
        let e = format!("{:#}", server_key_arg("neither").unwrap_err());
        assert!(e.contains("neither a key file nor a Z85 key"), "{e}");
    }
}
