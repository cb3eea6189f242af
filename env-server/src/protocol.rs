//! The wire protocol as types: what a client sends ([`Request`]), what the server answers
//! ([`Answer`] of a [`Reply`]), and the constants both sides must agree on. Messages are
//! MessagePack maps with named fields, encoded and decoded with rmp-serde; the server and
//! the GA's remote evaluator share these types, so a change on one side is a compile
//! error on the other. docs/protocol.md describes the same protocol and is checked
//! against these types (env-server/tests/protocol_doc.rs).
//!
//! Requests are decoded leniently on purpose: every request field is a [`Field`], which
//! keeps a value of the wrong type instead of failing the decode. The protocol refuses
//! each field with its own error code and in a fixed order (an unknown env before a bad
//! seed, a mistyped dtype before a mistyped action): a decoder that stopped at the first
//! bad field would pick the wire's field order instead.

use crate::env::Mode;
use rmpv::Value;
use serde::de::{DeserializeOwned, Error as _};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Protocol version. A client must send the same number in `hello`.
pub const PROTOCOL_VERSION: u64 = 1;

/// The gait-mode env id: one step runs a whole episode of a genome.
pub const GAIT_ENV_ID: &str = "cpggym/BioloidGait-v0";

/// The cpg-mode env id: one step is one control period.
pub const CPG_ENV_ID: &str = "cpggym/BioloidCPG-v0";

/// Registered environment ids and the mode each stands for.
pub const ENV_IDS: [(&str, Mode); 2] = [(GAIT_ENV_ID, Mode::Gait), (CPG_ENV_ID, Mode::Cpg)];

/// What the server offers, as listed in `hello`'s reply.
pub const CAPABILITIES: [&str; 7] = ["gait", "cpg", "step_many", "autoreset", "f32_bin", "render", "snapshot"];

/// The server's name and version, as sent in `hello` and `info`.
pub const SERVER_NAME: &str = concat!("cpggym-server ", env!("CARGO_PKG_VERSION"));

/// Error codes of typed error replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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
    /// The server's simulated-time budget (`serve --budget-sim-seconds`) is spent.
    BudgetExhausted,
    /// `render` of an env with nothing to draw: one that drives the real robot, whose
    /// torso pose nothing measures.
    NotRenderable,
    /// A bug on the server's side; the server keeps serving.
    Internal,
}

/// A typed error reply: its code, for programs, and a message, for people.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// What kind of refusal this is.
    pub code: Code,
    /// What was wrong, naming the field, key or env concerned.
    pub message: String,
}

impl Failure {
    /// A failure with a code and message.
    pub fn new(code: Code, message: impl Into<String>) -> Self {
        Self { code, message: message.into() }
    }
}

impl std::fmt::Display for Failure {
    /// Shown as the wire's map, `{"code": …, "message": …}`, so that a log reads as the reply did.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let wire = rmp_serde::to_vec_named(self).ok().and_then(|b| rmpv::decode::read_value(&mut b.as_slice()).ok());
        match wire {
            Some(v) => write!(f, "{v}"),
            None => write!(f, "{:?}: {}", self.code, self.message),
        }
    }
}

impl std::error::Error for Failure {}

/// One request field as the client sent it. A field of the wrong type is kept (as
/// [`Field::Wrong`]) rather than failing the decode, so that the handler refuses it
/// with the protocol's code for that field, in the protocol's order.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Field<T> {
    /// Not in the message.
    #[default]
    Absent,
    /// Sent as nil.
    Nil,
    /// Sent with the expected type.
    Given(T),
    /// Sent with another type: the value as it came.
    Wrong(Value),
}

impl<T> Field<T> {
    /// Whether the message lacks the field (such fields are left out when encoding).
    pub fn is_absent(&self) -> bool {
        matches!(self, Field::Absent)
    }

    /// The value, if it came with the expected type.
    pub fn given(&self) -> Option<&T> {
        match self {
            Field::Given(v) => Some(v),
            _ => None,
        }
    }

    /// The value, or `refusal` when the field is absent, nil or of another type.
    pub fn require(&self, refusal: impl FnOnce() -> Failure) -> Result<&T, Failure> {
        self.given().ok_or_else(refusal)
    }

    /// The value; nothing when the field is absent or nil; `refusal` when it has another type.
    pub fn optional(&self, refusal: impl FnOnce() -> Failure) -> Result<Option<&T>, Failure> {
        match self {
            Field::Absent | Field::Nil => Ok(None),
            Field::Given(v) => Ok(Some(v)),
            Field::Wrong(_) => Err(refusal()),
        }
    }
}

impl<T> From<T> for Field<T> {
    fn from(v: T) -> Self {
        Field::Given(v)
    }
}

impl<T: Serialize> Serialize for Field<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Field::Absent | Field::Nil => s.serialize_none(),
            Field::Given(v) => v.serialize(s),
            Field::Wrong(v) => v.serialize(s),
        }
    }
}

impl<'de, T: DeserializeOwned> Deserialize<'de> for Field<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        if v.is_nil() {
            return Ok(Field::Nil);
        }

        Ok(match T::deserialize(v.as_ref()) {
            Ok(t) => Field::Given(t),
            Err(_) => Field::Wrong(v),
        })
    }
}

/// Raw bytes as a MessagePack bin: a rendered frame's pixels.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Bin(pub Vec<u8>);

impl Serialize for Bin {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de> Deserialize<'de> for Bin {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Bytes;
        impl serde::de::Visitor<'_> for Bytes {
            type Value = Bin;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a bin")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Bin, E> {
                Ok(Bin(v.to_vec()))
            }
            fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Bin, E> {
                Ok(Bin(v))
            }
        }
        d.deserialize_bytes(Bytes)
    }
}

/// An array of float32 as the protocol carries it: a MessagePack bin of little-endian
/// float32, `4·n` bytes (docs/protocol.md, "Arrays"). The bytes are kept as they came,
/// so that a wrong length can be reported in bytes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct F32Bin(Vec<u8>);

impl F32Bin {
    /// The wire form of `xs`.
    pub fn from_f32s(xs: &[f32]) -> Self {
        Self(xs.iter().flat_map(|x| x.to_le_bytes()).collect())
    }

    /// The wire form of `xs`, each rounded to float32 (genes are f64 in the GA).
    pub fn from_f64s(xs: &[f64]) -> Self {
        Self(xs.iter().flat_map(|&x| (x as f32).to_le_bytes()).collect())
    }

    /// The bytes as sent.
    pub fn bytes(&self) -> &[u8] {
        &self.0
    }

    /// The numbers; a trailing partial number (a length not a multiple of 4) is dropped.
    pub fn to_f32s(&self) -> Vec<f32> {
        self.0.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    }
}

impl Serialize for F32Bin {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de> Deserialize<'de> for F32Bin {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Bin::deserialize(d).map(|b| F32Bin(b.0))
    }
}

/// Decodes an action: `want` float32 from a bin, with an optional `dtype` that must name
/// float32 when given. Refusals name what was wrong (a list, float64 bytes, a NaN).
pub fn action(value: &Field<F32Bin>, dtype: &Field<String>, want: usize) -> Result<Vec<f32>, Failure> {
    match dtype {
        Field::Absent => {}
        Field::Given(d) if d == "float32" || d == "<f4" => {}
        Field::Given(other) => return Err(Failure::new(Code::BadAction, format!("action dtype `{other}`: must be float32"))),
        Field::Nil | Field::Wrong(_) => return Err(Failure::new(Code::BadMessage, "field `dtype` must be a string")),
    }
    let bytes = match value {
        Field::Given(b) => b.bytes(),
        Field::Wrong(Value::Array(_)) => return Err(Failure::new(Code::BadAction, "action must be a bin of little-endian float32, not a list")),
        _ => return Err(Failure::new(Code::BadAction, "action must be a bin of little-endian float32")),
    };
    if bytes.len() != want * 4 {
        let hint = if bytes.len() == want * 8 { " (that is float64: send float32)" } else { "" };
        return Err(Failure::new(Code::BadAction, format!("action has {} bytes, expected {want} float32 = {} bytes{hint}", bytes.len(), want * 4)));
    }
    let xs = F32Bin(bytes.to_vec()).to_f32s();
    if let Some(i) = xs.iter().position(|x| !x.is_finite()) {
        return Err(Failure::new(Code::BadAction, format!("action element {i} is {} (NaN and inf are refused)", xs[i])));
    }
    Ok(xs)
}

/// A map whose keys the protocol leaves open, kept as MessagePack values: `make`'s
/// kwargs (keys of the env config, whose values are numbers, names, lists or nested
/// tables, typed only by `EnvConfig` itself) and `reset`'s options (none are defined).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OpenMap(pub Vec<(Value, Value)>);

impl OpenMap {
    /// The map of a TOML table (the GA's config overrides become `make` kwargs).
    pub fn from_toml(table: &toml::Table) -> Self {
        Self(table.iter().map(|(k, v)| (Value::from(k.as_str()), value_from_toml(v))).collect())
    }
}

impl Serialize for OpenMap {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.0.iter().map(|(k, v)| (k, v)))
    }
}

impl<'de> Deserialize<'de> for OpenMap {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match Value::deserialize(d)? {
            Value::Map(m) => Ok(Self(m)),
            other => Err(D::Error::custom(format!("expected a map, got {other}"))),
        }
    }
}

fn value_from_toml(v: &toml::Value) -> Value {
    match v {
        toml::Value::String(s) => Value::from(s.as_str()),
        toml::Value::Integer(i) => Value::from(*i),
        toml::Value::Float(f) => Value::from(*f),
        toml::Value::Boolean(b) => Value::Boolean(*b),
        toml::Value::Array(a) => Value::Array(a.iter().map(value_from_toml).collect()),
        toml::Value::Table(t) => Value::Map(t.iter().map(|(k, v)| (Value::from(k.as_str()), value_from_toml(v))).collect()),
        toml::Value::Datetime(d) => Value::from(d.to_string()),
    }
}

/// Converts one kwarg's MessagePack value to TOML for the config overlay, refusing what
/// TOML cannot hold (nil inside a list, bins, extension types) as a bad kwarg `key`.
pub fn toml_value(v: &Value, key: &str) -> Result<toml::Value, Failure> {
    let bad = || Failure::new(Code::BadKwargs, format!("kwarg `{key}`: unsupported value {v}"));
    Ok(match v {
        Value::Boolean(b) => toml::Value::Boolean(*b),
        Value::Integer(i) => toml::Value::Integer(i.as_i64().ok_or_else(bad)?),
        Value::F32(f) => toml::Value::Float(*f as f64),
        Value::F64(f) => toml::Value::Float(*f),
        Value::String(s) => toml::Value::String(s.as_str().ok_or_else(bad)?.to_string()),
        Value::Array(a) => toml::Value::Array(a.iter().map(|x| toml_value(x, key)).collect::<Result<_, _>>()?),
        Value::Map(m) => {
            let mut t = toml::Table::new();
            for (k, x) in m {
                let k = k.as_str().ok_or_else(bad)?;
                t.insert(k.to_string(), toml_value(x, key)?);
            }
            toml::Value::Table(t)
        }
        _ => return Err(bad()),
    })
}

/// `hello`: the handshake, first on every connection.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Hello {
    /// The protocol version the client speaks: [`PROTOCOL_VERSION`].
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub protocol: Field<u64>,
    /// Free text naming the client, for people.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub client: Field<String>,
    /// The access token, if the server has one.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub token: Field<String>,
}

/// `make`: a new env.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Make {
    /// One of [`ENV_IDS`].
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub env_id: Field<String>,
    /// Env config keys (`EnvConfig`) over its defaults.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub kwargs: Field<OpenMap>,
}

/// `reset`: a new episode.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Reset {
    /// The env handle.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub env: Field<u64>,
    /// Seed of the episode's randomness; nil draws a fresh one.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub seed: Field<u64>,
    /// Reset options: none are defined, so only nil or an empty map pass.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub options: Field<OpenMap>,
}

/// `step`: one action on one env.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Step {
    /// The env handle.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub env: Field<u64>,
    /// The action.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub action: Field<F32Bin>,
    /// `float32` (or `<f4`), if given.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub dtype: Field<String>,
}

/// `step_many`: one action on each of several envs, run in parallel.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct StepMany {
    /// The env handles, each at most once.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub envs: Field<Vec<Field<u64>>>,
    /// One action per env, in the same order.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub actions: Field<Vec<Field<F32Bin>>>,
    /// `float32` (or `<f4`), if given; applies to every action.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub dtype: Field<String>,
    /// Reset a finished env at once. Anything but `true` means no.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub autoreset: Field<bool>,
}

/// `close`: drop an env.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Close {
    /// The env handle.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub env: Field<u64>,
}

/// `render`: a frame of an env's current state.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Render {
    /// The env handle.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub env: Field<u64>,
    /// Pixels across; nil or absent for [`crate::render::DEFAULT_WIDTH`].
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub width: Field<u64>,
    /// Pixels down; nil or absent for [`crate::render::DEFAULT_HEIGHT`].
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub height: Field<u64>,
}

/// `snapshot`: an env's current state as the browser views draw it (link poses, sole
/// contacts, CPG outputs, support bars), and its scene if asked: how a client records
/// an episode for a replay page.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SnapshotRequest {
    /// The env handle.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub env: Field<u64>,
    /// Also send the scene (each link's boxes, the soles, the CPG output names); nil
    /// or absent for no.
    #[serde(skip_serializing_if = "Field::is_absent")]
    pub scene: Field<bool>,
}

/// A request, tagged on the wire by its `cmd` field.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    /// `hello`.
    Hello(Hello),
    /// `make`.
    Make(Make),
    /// `reset`.
    Reset(Reset),
    /// `step`.
    Step(Step),
    /// `step_many`.
    StepMany(StepMany),
    /// `close`.
    Close(Close),
    /// `render`.
    Render(Render),
    /// `snapshot`.
    Snapshot(SnapshotRequest),
    /// `info`: the server and this client's share of it.
    Info,
    /// `stats`: served-traffic statistics.
    Stats,
}

/// Every command, in the order error messages list them.
pub const COMMANDS: [&str; 10] = ["hello", "make", "reset", "step", "step_many", "close", "render", "snapshot", "info", "stats"];

/// Why a decoded map is not a request.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The map's `cmd`, when it has a string one: a command before `hello` is refused
    /// as such before anything else about it.
    pub cmd: Option<String>,
    /// The refusal otherwise.
    pub failure: Failure,
}

/// A received message that is a MessagePack map, not yet read as a request.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame(Vec<(Value, Value)>);

impl Frame {
    /// Decodes a message; anything but a MessagePack map is refused as `bad_message`.
    /// The map is read by rmpv, as the server always read it, so that bytes it cannot
    /// read get the same refusal word for word (rmp-serde words them, and a reserved
    /// marker, differently); its fields are then read through serde.
    pub fn decode(bytes: &[u8]) -> Result<Self, Failure> {
        match rmpv::decode::read_value(&mut &bytes[..]) {
            Ok(Value::Map(m)) => Ok(Self(m)),
            Ok(_) => Err(Failure::new(Code::BadMessage, "request must be a MessagePack map")),
            Err(e) => Err(Failure::new(Code::BadMessage, format!("not MessagePack: {e}"))),
        }
    }

    /// Reads the map as a request. Keys that are not strings are ignored, and of a key
    /// sent twice the first counts.
    pub fn into_request(self) -> Result<Request, Refusal> {
        let mut fields: Vec<(Value, Value)> = Vec::with_capacity(self.0.len());
        for (k, v) in self.0 {
            if k.is_str() && !fields.iter().any(|(seen, _)| seen.as_str() == k.as_str()) {
                fields.push((k, v));
            }
        }
        let cmd = match fields.iter().position(|(k, _)| k.as_str() == Some("cmd")) {
            Some(i) => match fields.remove(i).1 {
                Value::String(s) if s.is_str() => s.into_str().unwrap_or_default(),
                _ => return Err(Refusal { cmd: None, failure: Failure::new(Code::BadMessage, "request has no string field `cmd`") }),
            },
            None => return Err(Refusal { cmd: None, failure: Failure::new(Code::BadMessage, "request has no string field `cmd`") }),
        };
        // serde reads a MessagePack bin into a `String` as readily as a str (rmpv hands both
        // over as bytes), so a bin sent where a string belongs is put back as the mistyped
        // value it is, for its handler to refuse.
        let binaries: Vec<(String, Value)> =
            fields.iter().filter(|(_, v)| matches!(v, Value::Binary(_))).filter_map(|(k, v)| Some((k.as_str()?.to_string(), v.clone()))).collect();
        let body = Value::Map(fields);
        let parsed = match cmd.as_str() {
            "hello" => rmpv::ext::from_value(body).map(Request::Hello),
            "make" => rmpv::ext::from_value(body).map(Request::Make),
            "reset" => rmpv::ext::from_value(body).map(Request::Reset),
            "step" => rmpv::ext::from_value(body).map(Request::Step),
            "step_many" => rmpv::ext::from_value(body).map(Request::StepMany),
            "close" => rmpv::ext::from_value(body).map(Request::Close),
            "render" => rmpv::ext::from_value(body).map(Request::Render),
            "snapshot" => rmpv::ext::from_value(body).map(Request::Snapshot),
            "info" => Ok(Request::Info),
            "stats" => Ok(Request::Stats),
            other => {
                let failure = Failure::new(Code::UnknownCommand, format!("unknown command `{other}` (known: {})", COMMANDS.join(", ")));
                return Err(Refusal { cmd: Some(cmd), failure });
            }
        };
        // Every body field is a `Field`, which takes any value: this is reached only if
        // that ever stops being so.
        let mut request = parsed.map_err(|e| Refusal { failure: Failure::new(Code::BadMessage, format!("`{cmd}`: {e}")), cmd: Some(cmd) })?;
        if !binaries.is_empty() {
            let unbin = |field: &mut Field<String>, key: &str| {
                if let Some((_, v)) = binaries.iter().find(|(k, _)| k == key) {
                    *field = Field::Wrong(v.clone());
                }
            };
            match &mut request {
                Request::Hello(h) => {
                    unbin(&mut h.client, "client");
                    unbin(&mut h.token, "token");
                }
                Request::Make(m) => unbin(&mut m.env_id, "env_id"),
                Request::Step(st) => unbin(&mut st.dtype, "dtype"),
                Request::StepMany(st) => unbin(&mut st.dtype, "dtype"),
                _ => {}
            }
        }
        Ok(request)
    }
}

impl Request {
    /// Decodes a request.
    pub fn decode(bytes: &[u8]) -> Result<Self, Refusal> {
        Frame::decode(bytes).map_err(|failure| Refusal { cmd: None, failure })?.into_request()
    }

    /// Encodes the request as a MessagePack map with named fields.
    pub fn encode(&self) -> Result<Vec<u8>, rmp_serde::encode::Error> {
        rmp_serde::to_vec_named(self)
    }

    /// The command's name on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Request::Hello(_) => "hello",
            Request::Make(_) => "make",
            Request::Reset(_) => "reset",
            Request::Step(_) => "step",
            Request::StepMany(_) => "step_many",
            Request::Close(_) => "close",
            Request::Render(_) => "render",
            Request::Snapshot(_) => "snapshot",
            Request::Info => "info",
            Request::Stats => "stats",
        }
    }
}

/// How the server checks clients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Auth {
    /// No credential (loopback and `ipc://` only).
    None,
    /// A shared token in `hello` (over CURVE too, if `curve`).
    Token,
    /// CURVE alone: only a client that holds the server's public key gets through.
    Curve,
}

/// The reply to `hello`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HelloReply {
    /// The server's protocol version.
    pub protocol: u64,
    /// The server's name and version.
    pub server: String,
    /// What the server offers ([`CAPABILITIES`]).
    pub capabilities: Vec<String>,
    /// The env ids `make` takes.
    pub env_ids: Vec<String>,
    /// The largest message the server accepts (bytes).
    pub max_message_bytes: i64,
    /// How clients are checked.
    pub auth: Auth,
    /// Whether this build could encrypt with CURVE.
    pub curve_available: bool,
    /// Whether this link is encrypted: the server runs with `--curve-keys`. Absent from
    /// older servers, so it reads as false.
    #[serde(default)]
    pub curve: bool,
    /// The live view's URL (`serve --viewer`), nil if the server has none. Absent from
    /// older servers, so it reads as nil.
    #[serde(default)]
    pub viewer: Option<String>,
}

/// A box space: `shape` `[n]`, float32 bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Space {
    /// `[n]`.
    pub shape: Vec<u64>,
    /// Always `float32`.
    pub dtype: String,
    /// Lower bounds.
    pub low: F32Bin,
    /// Upper bounds.
    pub high: F32Bin,
}

/// The reply to `make`: the env's handle and what it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MakeReply {
    /// The handle later requests name.
    pub env: u64,
    /// The id it was made from.
    pub env_id: String,
    /// What one step means.
    pub mode: Mode,
    /// Seconds one step covers.
    pub dt: f64,
    /// Observations.
    pub observation_space: Space,
    /// Actions.
    pub action_space: Space,
    /// The driven joints.
    pub joint_names: Vec<String>,
    /// One name per action element.
    pub action_names: Vec<String>,
    /// One name per observation element.
    pub observation_names: Vec<String>,
    /// The full env config as TOML.
    pub config: String,
}

/// The reply to `reset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResetReply {
    /// The env handle.
    pub env: u64,
    /// The episode's first observation.
    pub obs: F32Bin,
    /// The episode's details. A server that sends none reads as the default world.
    #[serde(default)]
    pub info: ResetInfo,
}

/// A reset's `info`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ResetInfo {
    /// The physical parameters this episode runs with: the configured ones, with those
    /// of `[randomise]` drawn from the reset seed.
    pub world: crate::env::EpisodeWorld,
}

/// A step's `info` as a client reads it. The server sends the env's own `Info`, whose
/// names are static; a test checks that both encode alike. A field the server leaves
/// out reads as its default: a client that needs only `time` (the GA) keeps working
/// with a server whose info has grown or shrunk within one protocol version.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct StepInfo {
    /// Simulated time since reset (s).
    pub time: f64,
    /// Physics substeps since reset.
    pub sim_steps: u64,
    /// The episode so far.
    pub summary: crate::env::EpisodeSummary,
    /// Name of the configured fitness function.
    pub fitness_name: String,
    /// The episode's fitness, once it ended.
    pub fitness: Option<f64>,
    /// Whether the robot fell.
    pub fell: bool,
    /// What went wrong, if the episode ended on an error.
    pub error: Option<String>,
    /// What the backend cannot measure.
    pub unavailable: Vec<String>,
}

/// The reply to `step`, and each result of `step_many`. `I` is the step's info: the
/// env's own type when the server encodes, [`StepInfo`] when a client decodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepReply<I = StepInfo> {
    /// The env handle.
    pub env: u64,
    /// The observation after the step; after an autoreset, the new episode's first.
    pub obs: F32Bin,
    /// The step's reward.
    pub reward: f64,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode hit its time limit.
    pub truncated: bool,
    /// Details.
    pub info: I,
    /// After an autoreset, the finished episode's last observation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_obs: Option<F32Bin>,
}

/// The reply to `step_many`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound(serialize = "I: Serialize", deserialize = "I: DeserializeOwned"))]
pub struct StepManyReply<I = StepInfo> {
    /// One `step` reply (or error) per env, in the request's order.
    pub results: Vec<Answer<StepReply<I>>>,
}

/// The reply to `close`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CloseReply {
    /// The closed env's handle.
    pub env: u64,
}

/// The reply to `render`: the frame as uint8 `shape` = `[height, width, 3]`, rows
/// top first, RGB.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderReply {
    /// The env handle.
    pub env: u64,
    /// `[height, width, 3]`.
    pub shape: Vec<u64>,
    /// Always `uint8`.
    pub dtype: String,
    /// `height·width·3` bytes.
    pub frame: Bin,
}

/// The reply to `snapshot`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SnapshotReply {
    /// The env handle.
    pub env: u64,
    /// The state now.
    pub snapshot: crate::viewer::Snapshot,
    /// The scene, if asked for.
    pub scene: Option<crate::viewer::Scene>,
}

/// The reply to `info`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InfoReply {
    /// The server's protocol version.
    pub protocol: u64,
    /// The server's name and version.
    pub server: String,
    /// The endpoint bound.
    pub endpoint: String,
    /// Sessions open.
    pub sessions: u64,
    /// Envs open, all clients'.
    pub envs: u64,
    /// Envs this client has open.
    pub my_envs: u64,
    /// Worker threads.
    pub workers: u64,
    /// Seconds after which a silent session is reclaimed.
    pub idle_timeout_s: f64,
}

/// Latency percentiles (µs, receipt to reply).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// The reply to `stats`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsReply {
    /// Seconds since start.
    pub uptime_s: f64,
    /// Requests answered.
    pub requests: u64,
    /// Error replies sent.
    pub errors: u64,
    /// Env steps served.
    pub steps: u64,
    /// Simulated seconds served.
    pub sim_seconds: f64,
    /// Seconds spent computing requests: with `steps`, the server-side cost of a step
    /// without transport.
    pub compute_seconds: f64,
    /// Over the last 20 000 requests.
    pub latency_us: Latency,
    /// Simulated seconds per second of worker compute.
    pub real_time_factor: f64,
    /// Simulated seconds per second of uptime.
    pub real_time_factor_uptime: f64,
    /// The server's simulated-time budget (`serve --budget-sim-seconds`), nil if none.
    pub budget_sim_seconds: Option<f64>,
    /// What the asking client's own session was served.
    pub session: SessionStats,
}

/// What one session was served, in `stats`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionStats {
    /// Env steps served (`step_many` counts each env).
    pub steps: u64,
    /// Simulated seconds served.
    pub sim_seconds: f64,
    /// Seconds spent computing its requests.
    pub compute_seconds: f64,
}

/// The reply to any request: its body, without the `ok` envelope ([`Answer`] adds it).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Reply<I = StepInfo> {
    /// To `hello`.
    Hello(HelloReply),
    /// To `make` (boxed: it is the largest and the rarest).
    Make(Box<MakeReply>),
    /// To `reset`.
    Reset(ResetReply),
    /// To `step`.
    Step(StepReply<I>),
    /// To `step_many`.
    StepMany(StepManyReply<I>),
    /// To `close`.
    Close(CloseReply),
    /// To `render`.
    Render(RenderReply),
    /// To `snapshot`.
    Snapshot(SnapshotReply),
    /// To `info`.
    Info(InfoReply),
    /// To `stats`.
    Stats(StatsReply),
}

/// A reply on the wire: `{"ok": true, …fields}`, or `{"ok": false, "error": {code,
/// message}}`. A client decodes the body type it expects for the request it sent.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer<T> {
    /// Done; the reply's fields.
    Ok(T),
    /// Refused or failed.
    Err(Failure),
}

impl<T> Answer<T> {
    /// The body, or the failure.
    pub fn into_result(self) -> Result<T, Failure> {
        match self {
            Answer::Ok(v) => Ok(v),
            Answer::Err(f) => Err(f),
        }
    }

    /// Whether this is an error reply.
    pub fn is_err(&self) -> bool {
        matches!(self, Answer::Err(_))
    }
}

impl<T> From<Result<T, Failure>> for Answer<T> {
    fn from(r: Result<T, Failure>) -> Self {
        match r {
            Ok(v) => Answer::Ok(v),
            Err(f) => Answer::Err(f),
        }
    }
}

impl<T: Serialize> Answer<T> {
    /// Encodes the reply as a MessagePack map with named fields.
    pub fn encode(&self) -> Result<Vec<u8>, rmp_serde::encode::Error> {
        rmp_serde::to_vec_named(self)
    }
}

impl<T: DeserializeOwned> Answer<T> {
    /// Decodes a reply whose body should be a `T`.
    pub fn decode(bytes: &[u8]) -> Result<Self, rmp_serde::decode::Error> {
        rmp_serde::from_slice(bytes)
    }
}

impl<T: Serialize> Serialize for Answer<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Done<'a, T> {
            ok: bool,
            #[serde(flatten)]
            body: &'a T,
        }
        #[derive(Serialize)]
        struct Failed<'a> {
            ok: bool,
            error: &'a Failure,
        }
        match self {
            Answer::Ok(body) => Done { ok: true, body }.serialize(s),
            Answer::Err(error) => Failed { ok: false, error }.serialize(s),
        }
    }
}

impl<'de, T: DeserializeOwned> Deserialize<'de> for Answer<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // The envelope decides how to read the rest, so the map is read whole first. The
        // part chosen is then read by rmp-serde again, not by rmpv's own deserializer,
        // which expects enums (error codes, modes) in its compact form, not as names.
        let v = Value::deserialize(d)?;
        let field = |name: &str| v.as_map().and_then(|m| m.iter().find(|(k, _)| k.as_str() == Some(name))).map(|(_, x)| x);
        let reread = |part: &Value| -> Result<Vec<u8>, D::Error> {
            let mut b = Vec::new();
            rmpv::encode::write_value(&mut b, part).map_err(D::Error::custom)?;
            Ok(b)
        };
        match field("ok").and_then(Value::as_bool) {
            Some(true) => rmp_serde::from_slice(&reread(&v)?).map(Answer::Ok).map_err(D::Error::custom),
            Some(false) => {
                let error = field("error").ok_or_else(|| D::Error::custom("an error reply without `error`"))?;
                rmp_serde::from_slice(&reread(error)?).map(Answer::Err).map_err(D::Error::custom)
            }
            None => Err(D::Error::custom("a reply without a boolean `ok`")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wire(v: &Value) -> Vec<u8> {
        let mut b = Vec::new();
        rmpv::encode::write_value(&mut b, v).unwrap();
        b
    }

    fn map(entries: Vec<(&str, Value)>) -> Value {
        Value::Map(entries.into_iter().map(|(k, v)| (Value::from(k), v)).collect())
    }

    #[test]
    fn a_mistyped_field_is_kept_for_its_handler_to_refuse() {
        let r = Request::decode(&wire(&map(vec![("cmd", "reset".into()), ("env", 4.into()), ("seed", "x".into()), ("options", Value::Nil)]))).unwrap();
        let Request::Reset(r) = r else { panic!("not a reset: {r:?}") };
        assert_eq!(r.env, Field::Given(4));
        assert_eq!(r.seed, Field::Wrong("x".into()));
        assert_eq!(r.options, Field::Nil);
        let r = Request::decode(&wire(&map(vec![("cmd", "step".into()), ("env", (-1).into()), ("action", Value::Array(vec![0.into()]))]))).unwrap();
        let Request::Step(s) = r else { panic!("not a step: {r:?}") };
        assert!(matches!(s.env, Field::Wrong(_)), "a negative handle is no handle");
        assert!(matches!(s.action, Field::Wrong(Value::Array(_))), "a list of small ints is no bin");
        assert_eq!(s.dtype, Field::Absent);
    }

    #[test]
    fn a_bin_where_a_string_belongs_is_mistyped_and_a_str_is_not() {
        let bin = Value::Binary(b"cpggym/BioloidCPG-v0".to_vec());
        let r = Request::decode(&wire(&map(vec![("cmd", "make".into()), ("env_id", bin.clone())]))).unwrap();
        let Request::Make(m) = r else { panic!("not a make: {r:?}") };
        assert_eq!(m.env_id, Field::Wrong(bin));
        let r = Request::decode(&wire(&map(vec![("cmd", "make".into()), ("env_id", "cpggym/BioloidCPG-v0".into())]))).unwrap();
        let Request::Make(m) = r else { panic!("not a make: {r:?}") };
        assert_eq!(m.env_id, Field::Given("cpggym/BioloidCPG-v0".to_string()));
        let r = Request::decode(&wire(&map(vec![("cmd", "hello".into()), ("client", "c".into()), ("token", Value::Binary(b"t".to_vec()))]))).unwrap();
        let Request::Hello(h) = r else { panic!("not a hello: {r:?}") };
        assert_eq!(h.client, Field::Given("c".to_string()));
        assert!(matches!(h.token, Field::Wrong(Value::Binary(_))));
        let r = Request::decode(&wire(&map(vec![("cmd", "step".into()), ("env", 1.into()), ("dtype", Value::Binary(b"float32".to_vec()))]))).unwrap();
        let Request::Step(st) = r else { panic!("not a step: {r:?}") };
        assert!(matches!(st.dtype, Field::Wrong(Value::Binary(_))));
    }

    #[test]
    fn frames_that_are_no_requests_are_told_apart() {
        let refused = |bytes: &[u8]| Request::decode(bytes).unwrap_err();
        assert_eq!(refused(b"").failure.code, Code::BadMessage);
        assert!(refused(&[0x81, 0xa3]).failure.message.starts_with("not MessagePack"), "a map cut short");
        assert_eq!(refused(&[0xc1]).failure.message, "request must be a MessagePack map", "rmpv reads the reserved marker as a value");
        assert_eq!(refused(&wire(&Value::Array(vec![1.into()]))).failure.message, "request must be a MessagePack map");
        let no_cmd = refused(&wire(&map(vec![("cmd", 0.into())])));
        assert_eq!((no_cmd.cmd, no_cmd.failure.code), (None, Code::BadMessage));
        let unknown = refused(&wire(&map(vec![("cmd", "teleport".into())])));
        assert_eq!((unknown.cmd.as_deref(), unknown.failure.code), (Some("teleport"), Code::UnknownCommand));
        // A key sent twice: the first counts, as it always did.
        let twice = Value::Map(vec![("cmd".into(), "close".into()), ("env".into(), 1.into()), ("env".into(), 2.into()), (Value::from(7), 3.into())]);
        assert_eq!(Request::decode(&wire(&twice)).unwrap(), Request::Close(Close { env: Field::Given(1) }));
    }

    #[test]
    fn actions_are_checked_dtype_first_then_shape_then_values() {
        let bin = F32Bin::from_f32s(&[0.5, f32::NAN]);
        let code = |a: &Field<F32Bin>, d: &Field<String>, want| action(a, d, want).unwrap_err().code;
        assert_eq!(code(&Field::Wrong(Value::Array(vec![])), &Field::Wrong(1.into()), 2), Code::BadMessage);
        assert_eq!(code(&Field::Wrong(Value::Array(vec![])), &Field::Given("float64".into()), 2), Code::BadAction);
        assert!(action(&Field::Nil, &Field::Absent, 2).unwrap_err().message.ends_with("float32"));
        assert!(action(&bin.clone().into(), &Field::Absent, 1).unwrap_err().message.contains("float64"));
        assert!(action(&bin.clone().into(), &Field::Given("<f4".into()), 2).unwrap_err().message.contains("element 1"));
        assert_eq!(action(&F32Bin::from_f64s(&[0.25, -1.0]).into(), &Field::Absent, 2).unwrap(), vec![0.25, -1.0]);
    }

    #[test]
    fn codes_are_spelt_in_snake_case() {
        assert_eq!(Failure::new(Code::StepBeforeReset, "x").to_string(), r#"{"code": "step_before_reset", "message": "x"}"#);
        let back: Code = rmp_serde::from_slice(&rmp_serde::to_vec(&Code::UnknownEnvId).unwrap()).unwrap();
        assert_eq!(back, Code::UnknownEnvId);
    }

    #[test]
    fn an_answer_is_read_by_its_envelope() {
        let ok = Answer::Ok(CloseReply { env: 3 }).encode().unwrap();
        assert_eq!(rmpv::decode::read_value(&mut ok.as_slice()).unwrap(), map(vec![("ok", true.into()), ("env", 3.into())]));
        assert_eq!(Answer::<CloseReply>::decode(&ok).unwrap(), Answer::Ok(CloseReply { env: 3 }));
        let err = Answer::<CloseReply>::Err(Failure::new(Code::UnknownEnv, "no env 3")).encode().unwrap();
        assert_eq!(Answer::<CloseReply>::decode(&err).unwrap().into_result().unwrap_err().code, Code::UnknownEnv);
        assert!(Answer::<CloseReply>::decode(&wire(&map(vec![("env", 3.into())]))).is_err());
    }

    #[test]
    fn the_envs_step_info_and_the_clients_encode_alike() {
        let info = crate::env::Info {
            time: 1.5,
            sim_steps: 300,
            summary: crate::env::EpisodeSummary { duration: 1.5, max_forward: 0.25, fell: true, ..Default::default() },
            fitness_name: "gait",
            fitness: Some(0.125),
            fell: true,
            error: Some("physics blew up".into()),
            unavailable: vec!["torso_pose"],
        };
        let sent = rmp_serde::to_vec_named(&info).unwrap();
        let read: StepInfo = rmp_serde::from_slice(&sent).unwrap();
        assert_eq!(read.fitness_name, "gait");
        assert_eq!(rmp_serde::to_vec_named(&read).unwrap(), sent);
    }

    #[test]
    fn kwargs_from_toml_keep_their_types() {
        let t: toml::Table = toml::from_str("preset = \"bioloid8-arm\"\ngain = 0.25\ndof = 8\n[sim]\ndt = 0.001").unwrap();
        let m = OpenMap::from_toml(&t);
        for (k, v) in &m.0 {
            let k = k.as_str().unwrap();
            assert_eq!(&toml_value(v, k).unwrap(), &t[k], "{k}");
        }
        assert_eq!(toml_value(&Value::Nil, "x").unwrap_err().code, Code::BadKwargs);
    }
}
