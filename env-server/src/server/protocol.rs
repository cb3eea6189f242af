//! The wire protocol: MessagePack maps in, MessagePack maps out. See docs/protocol.md.

use rmpv::Value;

/// Protocol version. A client must send the same number in `hello`.
pub const PROTOCOL_VERSION: u64 = 1;

/// Registered environment ids and the mode each stands for.
pub const ENV_IDS: &[(&str, &str)] = &[("cpggym/BioloidGait-v0", "gait"), ("cpggym/BioloidCPG-v0", "cpg")];

/// Error codes of typed error replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Code {
    /// The frame is not a MessagePack map with a `cmd` string, or a field has a wrong type.
    BadMessage,
    /// `cmd` names no command.
    UnknownCommand,
    /// A command other than `hello` before the handshake.
    HandshakeRequired,
    /// The client speaks another protocol version.
    ProtocolMismatch,
    /// Missing or wrong access token.
    Unauthorized,
    /// `make` with an id that is not registered.
    UnknownEnvId,
    /// `make` with a kwarg that is unknown or has a bad value.
    BadKwargs,
    /// An env handle this client does not own.
    UnknownEnv,
    /// An action of the wrong shape or dtype, or with NaN or inf.
    BadAction,
    /// `step` before `reset`.
    StepBeforeReset,
    /// `step` after the episode ended.
    EpisodeOver,
    /// The client has too many requests queued or envs open.
    TooManyRequests,
    /// The server drives the real robot and another client owns it.
    RobotBusy,
    /// The robot hardware failed (bus, missing servo, a servo protecting itself).
    RobotError,
    /// A bug on the server's side; the server keeps serving.
    Internal,
}

impl Code {
    /// The code's name on the wire.
    pub fn as_str(&self) -> &'static str {
        match self {
            Code::BadMessage => "bad_message",
            Code::UnknownCommand => "unknown_command",
            Code::HandshakeRequired => "handshake_required",
            Code::ProtocolMismatch => "protocol_mismatch",
            Code::Unauthorized => "unauthorized",
            Code::UnknownEnvId => "unknown_env_id",
            Code::BadKwargs => "bad_kwargs",
            Code::UnknownEnv => "unknown_env",
            Code::BadAction => "bad_action",
            Code::StepBeforeReset => "step_before_reset",
            Code::EpisodeOver => "episode_over",
            Code::TooManyRequests => "too_many_requests",
            Code::RobotBusy => "robot_busy",
            Code::RobotError => "robot_error",
            Code::Internal => "internal",
        }
    }
}

/// A typed error reply.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// Code.
    pub code: Code,
    /// Human-readable message.
    pub message: String,
}

impl Failure {
    /// A failure with a code and message.
    pub fn new(code: Code, message: impl Into<String>) -> Self {
        Self { code, message: message.into() }
    }
}

/// Builds a MessagePack map from string keys.
pub fn map(entries: Vec<(&str, Value)>) -> Value {
    Value::Map(entries.into_iter().map(|(k, v)| (Value::from(k), v)).collect())
}

/// An `ok` reply with the given fields.
pub fn ok(mut entries: Vec<(&str, Value)>) -> Value {
    entries.insert(0, ("ok", Value::Boolean(true)));
    map(entries)
}

/// An error reply.
pub fn error(f: &Failure) -> Value {
    map(vec![
        ("ok", Value::Boolean(false)),
        ("error", map(vec![("code", Value::from(f.code.as_str())), ("message", Value::from(f.message.as_str()))])),
    ])
}

/// Encodes a reply; encoding a `Value` into a `Vec` cannot fail short of memory.
pub fn encode(v: &Value) -> Vec<u8> {
    let mut buf = Vec::with_capacity(256);
    if rmpv::encode::write_value(&mut buf, v).is_err() {
        buf.clear();
    }
    buf
}

/// Float32 little-endian bytes of a slice.
pub fn f32_bin(xs: &[f32]) -> Value {
    let mut b = Vec::with_capacity(xs.len() * 4);
    for x in xs {
        b.extend_from_slice(&x.to_le_bytes());
    }
    Value::Binary(b)
}

/// Looks a key up in a map value.
pub fn get<'a>(v: &'a Value, key: &str) -> Option<&'a Value> {
    v.as_map()?.iter().find(|(k, _)| k.as_str() == Some(key)).map(|(_, v)| v)
}

/// A required unsigned integer field.
pub fn get_u64(v: &Value, key: &str) -> Result<u64, Failure> {
    get(v, key).and_then(|x| x.as_u64()).ok_or_else(|| Failure::new(Code::BadMessage, format!("field `{key}` must be a non-negative integer")))
}

/// Decodes an action: a bin of little-endian float32 (the protocol's array encoding),
/// with an optional `dtype` that must be `float32` when given.
pub fn decode_f32(v: &Value, dtype: Option<&Value>, want: usize) -> Result<Vec<f32>, Failure> {
    if let Some(d) = dtype {
        match d.as_str() {
            Some("float32") | Some("<f4") => {}
            Some(other) => return Err(Failure::new(Code::BadAction, format!("action dtype `{other}`: must be float32"))),
            None => return Err(Failure::new(Code::BadMessage, "field `dtype` must be a string")),
        }
    }
    let bytes = match v {
        Value::Binary(b) => b,
        Value::Array(_) => return Err(Failure::new(Code::BadAction, "action must be a bin of little-endian float32, not a list")),
        _ => return Err(Failure::new(Code::BadAction, "action must be a bin of little-endian float32")),
    };
    if bytes.len() != want * 4 {
        let hint = if bytes.len() == want * 8 { " (that is float64: send float32)" } else { "" };
        return Err(Failure::new(Code::BadAction, format!("action has {} bytes, expected {want} float32 = {} bytes{hint}", bytes.len(), want * 4)));
    }
    let xs: Vec<f32> = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    if let Some(i) = xs.iter().position(|x| !x.is_finite()) {
        return Err(Failure::new(Code::BadAction, format!("action element {i} is {} (NaN and inf are refused)", xs[i])));
    }
    Ok(xs)
}

/// Converts a MessagePack value to TOML for the config overlay. Nil has no TOML form.
pub fn to_toml(v: &Value, key: &str) -> Result<toml::Value, Failure> {
    let bad = || Failure::new(Code::BadKwargs, format!("kwarg `{key}`: unsupported value {v}"));
    Ok(match v {
        Value::Boolean(b) => toml::Value::Boolean(*b),
        Value::Integer(i) => toml::Value::Integer(i.as_i64().ok_or_else(bad)?),
        Value::F32(f) => toml::Value::Float(*f as f64),
        Value::F64(f) => toml::Value::Float(*f),
        Value::String(s) => toml::Value::String(s.as_str().ok_or_else(bad)?.to_string()),
        Value::Array(a) => toml::Value::Array(a.iter().map(|x| to_toml(x, key)).collect::<Result<_, _>>()?),
        Value::Map(m) => {
            let mut t = toml::Table::new();
            for (k, x) in m {
                let k = k.as_str().ok_or_else(bad)?;
                t.insert(k.to_string(), to_toml(x, key)?);
            }
            toml::Value::Table(t)
        }
        _ => return Err(bad()),
    })
}
