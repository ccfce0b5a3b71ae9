//! ROS 2 messages decoded by the schema that an MCAP file carries: the `ros2msg` text
//! (the message's own definition, then each type it uses after a line of `=` and
//! `MSG: pkg/Type`) read into field lists, and a CDR payload walked by them into a
//! [`Value`] tree. Classic CDR (XCDR1, what ROS 2's middlewares and `rosbags` write):
//! a 4-byte encapsulation header, little- or big-endian, each primitive aligned to its
//! size from the payload's start; strings as a `u32` length with the NUL; sequences
//! as a `u32` count; fixed arrays without one. XCDR2's plain encodings (alignment at
//! most 4) are read too; parameter lists are refused.

use std::collections::HashMap;

/// A decoded field.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
    Text(String),
    List(Vec<Value>),
    Struct(Vec<(String, Value)>),
}

impl Value {
    /// The field `name` of a struct.
    pub fn field(&self, name: &str) -> Option<&Value> {
        match self {
            Value::Struct(fields) => fields.iter().find(|(n, _)| n == name).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The field at a dotted path (`pose.pose.position.x`).
    pub fn at(&self, path: &str) -> Option<&Value> {
        path.split('.').try_fold(self, |v, name| v.field(name))
    }

    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Float(x) => Some(x),
            Value::Int(i) => Some(i as f64),
            Value::UInt(u) => Some(u as f64),
            _ => None,
        }
    }

    pub fn as_list(&self) -> Option<&[Value]> {
        match self {
            Value::List(items) => Some(items),
            _ => None,
        }
    }

    /// An id's text: a string as it is, an integer in decimal.
    pub fn as_id(&self) -> Option<String> {
        match self {
            Value::Text(s) => Some(s.clone()),
            Value::Int(i) => Some(i.to_string()),
            Value::UInt(u) => Some(u.to_string()),
            _ => None,
        }
    }

    /// Seconds of a `builtin_interfaces/Time` (`sec`, `nanosec`; ROS 1's `secs`,
    /// `nsecs`): `sec + nanosec * 1e-9`, as a reader of the same fields in Python
    /// computes it.
    pub fn as_seconds(&self) -> Option<f64> {
        let sec = self.field("sec").or_else(|| self.field("secs"))?.as_f64()?;
        let nanosec = self.field("nanosec").or_else(|| self.field("nsecs"))?.as_f64()?;
        Some(sec + nanosec * 1e-9)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Primitive {
    Bool,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Text,
}

impl Primitive {
    fn of(name: &str) -> Option<Self> {
        // A bounded string (`string<=10`) is a string.
        let name = name.split("<=").next().unwrap_or(name);
        Some(match name {
            "bool" => Primitive::Bool,
            "int8" => Primitive::I8,
            "uint8" | "byte" | "char" => Primitive::U8,
            "int16" => Primitive::I16,
            "uint16" => Primitive::U16,
            "int32" => Primitive::I32,
            "uint32" => Primitive::U32,
            "int64" => Primitive::I64,
            "uint64" => Primitive::U64,
            "float32" => Primitive::F32,
            "float64" => Primitive::F64,
            "string" => Primitive::Text,
            _ => return None,
        })
    }
}

#[derive(Clone, Debug, PartialEq)]
enum FieldType {
    Primitive(Primitive),
    /// A message type by its full name (`geometry_msgs/Point`).
    Message(String),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Arity {
    One,
    Fixed(usize),
    /// A sequence, bounded or not: a count, then the items.
    Sequence,
}

#[derive(Clone, Debug, PartialEq)]
struct Field {
    name: String,
    ty: FieldType,
    arity: Arity,
}

/// A message type's schema: its fields and those of every type it uses.
#[derive(Clone, Debug)]
pub struct Schema {
    root: String,
    types: HashMap<String, Vec<Field>>,
}

/// `pkg/msg/Type` as `pkg/Type`, the one spelling the schema's blocks are looked up by.
pub fn type_name(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

/// The full name of a field's type `ty` written in package `pkg`'s definition.
fn resolve(ty: &str, pkg: &str) -> String {
    match ty {
        "Header" => "std_msgs/Header".into(),
        "time" => "builtin_interfaces/Time".into(),
        "duration" => "builtin_interfaces/Duration".into(),
        _ if ty.contains('/') => type_name(ty),
        _ => format!("{pkg}/{ty}"),
    }
}

/// One definition line's field; `None` for a blank line, a comment or a constant.
fn parse_field(line: &str, pkg: &str) -> Result<Option<Field>, String> {
    let line = line.split('#').next().unwrap_or("").trim();
    if line.is_empty() {
        return Ok(None);
    }
    let mut words = line.split_whitespace();
    let (Some(ty), Some(name)) = (words.next(), words.next()) else {
        return Err(format!("cannot read the definition line '{line}'"));
    };
    // A constant: `int32 X=1`, `string S = "a"`.
    if name.contains('=') || words.next().is_some_and(|w| w.starts_with('=')) {
        return Ok(None);
    }
    let (base, arity) = match ty.split_once('[') {
        None => (ty, Arity::One),
        Some((base, rest)) => {
            let inside = rest.strip_suffix(']').ok_or_else(|| format!("cannot read the type '{ty}'"))?;
            let arity = if inside.is_empty() || inside.starts_with("<=") {
                Arity::Sequence
            } else {
                Arity::Fixed(inside.parse().map_err(|_| format!("cannot read the array size of '{ty}'"))?)
            };
            (base, arity)
        }
    };
    if base.starts_with("wstring") {
        return Err(format!("field '{name}' is a wstring, which pedcast does not read"));
    }
    let ty = match Primitive::of(base) {
        Some(p) => FieldType::Primitive(p),
        None => FieldType::Message(resolve(base, pkg)),
    };
    Ok(Some(Field { name: name.into(), ty, arity }))
}

/// The definitions ROS 2 builds in, for a schema that uses them without its own block.
const BUILTINS: [(&str, &str); 2] = [
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec"),
];

/// Deepest nesting decoded: a schema whose types contain themselves is refused, not
/// followed until the stack runs out.
const MAX_DEPTH: usize = 32;

impl Schema {
    /// Reads a `ros2msg` schema of type `name` (`pkg/msg/Type` or `pkg/Type`).
    pub fn parse(name: &str, text: &str) -> Result<Self, String> {
        let root = type_name(name);
        let mut types = HashMap::new();
        let mut current = root.clone();
        let mut fields = Vec::new();
        for line in text.lines() {
            let trimmed = line.trim();
            if trimmed.len() >= 3 && trimmed.chars().all(|c| c == '=') {
                types.insert(std::mem::take(&mut current), std::mem::take(&mut fields));
                continue;
            }
            if let Some(next) = trimmed.strip_prefix("MSG:") {
                current = type_name(next.trim());
                continue;
            }
            let pkg = current.split('/').next().unwrap_or("");
            fields.extend(parse_field(line, pkg)?);
        }
        types.insert(current, fields);
        types.remove("");
        for (builtin, text) in BUILTINS {
            if !types.contains_key(builtin) {
                let fields = text.lines().filter_map(|l| parse_field(l, "builtin_interfaces").ok().flatten()).collect();
                types.insert(builtin.to_string(), fields);
            }
        }
        let schema = Schema { root, types };
        for (owner, fields) in &schema.types {
            for f in fields {
                if let FieldType::Message(t) = &f.ty {
                    if !schema.types.contains_key(t) {
                        return Err(format!("type {owner} uses {t}, which the schema does not define"));
                    }
                }
            }
        }
        Ok(schema)
    }

    /// Whether the root message has a field `name`.
    pub fn has_field(&self, name: &str) -> bool {
        self.types.get(&self.root).is_some_and(|f| f.iter().any(|f| f.name == name))
    }

    /// Decodes one CDR payload (with its encapsulation header).
    pub fn decode(&self, payload: &[u8]) -> Result<Value, String> {
        let Some(header) = payload.get(..4) else {
            return Err("the message has no CDR header (under 4 bytes)".into());
        };
        let (little, max_align) = match (header[0], header[1]) {
            (0, 0) => (false, 8),
            (0, 1) => (true, 8),
            (0, 6) | (0, 0x0a) => (false, 4),
            (0, 7) | (0, 0x0b) => (true, 4),
            (a, b) => return Err(format!("CDR encapsulation {a:#04x}{b:02x} is not plain CDR")),
        };
        let mut r = Reader { data: &payload[4..], pos: 0, little, max_align };
        self.message(&mut r, &self.root, 0)
    }

    fn message(&self, r: &mut Reader, ty: &str, depth: usize) -> Result<Value, String> {
        if depth > MAX_DEPTH {
            return Err(format!("the schema nests deeper than {MAX_DEPTH} types (at {ty})"));
        }
        let fields = self.types.get(ty).ok_or_else(|| format!("the schema does not define {ty}"))?;
        let mut out = Vec::with_capacity(fields.len());
        for f in fields {
            let value = match f.arity {
                Arity::One => self.one(r, &f.ty, depth)?,
                Arity::Fixed(n) => Value::List(self.many(r, &f.ty, n, depth)?),
                Arity::Sequence => {
                    let n = r.u32()? as usize;
                    // Each item takes a byte at least: a count beyond the bytes left is
                    // a corrupt message, not an allocation to try.
                    if n > r.left() && !matches!(&f.ty, FieldType::Message(t) if self.is_empty(t)) {
                        return Err(format!("field {}: {n} items in {} bytes left", f.name, r.left()));
                    }
                    Value::List(self.many(r, &f.ty, n, depth)?)
                }
            };
            out.push((f.name.clone(), value));
        }
        Ok(Value::Struct(out))
    }

    fn is_empty(&self, ty: &str) -> bool {
        self.types.get(ty).is_some_and(Vec::is_empty)
    }

    fn many(&self, r: &mut Reader, ty: &FieldType, n: usize, depth: usize) -> Result<Vec<Value>, String> {
        (0..n).map(|_| self.one(r, ty, depth)).collect()
    }

    fn one(&self, r: &mut Reader, ty: &FieldType, depth: usize) -> Result<Value, String> {
        match ty {
            FieldType::Message(t) => self.message(r, t, depth + 1),
            FieldType::Primitive(p) => r.primitive(*p),
        }
    }
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

impl Reader<'_> {
    fn left(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let align = N.min(self.max_align);
        self.pos = self.pos.div_ceil(align) * align;
        let bytes = self
            .data
            .get(self.pos..self.pos + N)
            .ok_or_else(|| format!("the message ends early (at byte {} of {})", self.pos + 4, self.data.len() + 4))?;
        self.pos += N;
        let mut out = [0; N];
        out.copy_from_slice(bytes);
        if !self.little {
            out.reverse();
        }
        Ok(out)
    }

    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take()?))
    }

    fn primitive(&mut self, p: Primitive) -> Result<Value, String> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.take::<1>()?[0] != 0),
            Primitive::I8 => Value::Int(i8::from_le_bytes(self.take()?) as i64),
            Primitive::U8 => Value::UInt(self.take::<1>()?[0] as u64),
            Primitive::I16 => Value::Int(i16::from_le_bytes(self.take()?) as i64),
            Primitive::U16 => Value::UInt(u16::from_le_bytes(self.take()?) as u64),
            Primitive::I32 => Value::Int(i32::from_le_bytes(self.take()?) as i64),
            Primitive::U32 => Value::UInt(self.u32()? as u64),
            Primitive::I64 => Value::Int(i64::from_le_bytes(self.take()?)),
            Primitive::U64 => Value::UInt(u64::from_le_bytes(self.take()?)),
            Primitive::F32 => Value::Float(f32::from_le_bytes(self.take()?) as f64),
            Primitive::F64 => Value::Float(f64::from_le_bytes(self.take()?)),
            Primitive::Text => {
                let n = self.u32()? as usize;
                let bytes = self
                    .data
                    .get(self.pos..self.pos.saturating_add(n))
                    .ok_or_else(|| format!("a string of {n} bytes runs past the message's end"))?;
                self.pos += n;
                // The length counts the closing NUL.
                let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
                Value::Text(String::from_utf8_lossy(text).into_owned())
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CDR writer for the tests: little-endian, aligned as the reader expects.
    struct Out(Vec<u8>);
    impl Out {
        fn new() -> Self {
            Out(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        /// A primitive of N bytes, aligned to N.
        fn put<const N: usize>(&mut self, bytes: [u8; N]) -> &mut Self {
            self.align(N);
            self.0.extend(bytes);
            self
        }
        fn u32(&mut self, v: u32) -> &mut Self {
            self.put(v.to_le_bytes())
        }
        fn i32(&mut self, v: i32) -> &mut Self {
            self.put(v.to_le_bytes())
        }
        fn f64(&mut self, v: f64) -> &mut Self {
            self.put(v.to_le_bytes())
        }
        fn u64(&mut self, v: u64) -> &mut Self {
            self.put(v.to_le_bytes())
        }
        fn u8(&mut self, v: u8) -> &mut Self {
            self.put([v])
        }
        fn text(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.0.extend(s.as_bytes());
            self.0.push(0);
            self
        }
    }

    const PEOPLE: &str = "std_msgs/Header header\nPerson[] people\n\
        ================================================================================\n\
        MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
        ================================================================================\n\
        MSG: people_msgs/Person\n# a comment\nuint8 KIND=3  # a constant\nstring name\n\
        geometry_msgs/Point position\nfloat64[2] extra\nstring<=8[] tags\n\
        ================================================================================\n\
        MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";

    /// A message written by hand field by field (alignment padding included) reads back
    /// to its values; the builtin Time needs no block of its own.
    #[test]
    fn a_message_reads_back_by_its_schema() {
        let schema = Schema::parse("people_msgs/msg/People", PEOPLE).unwrap();
        let mut m = Out::new();
        m.i32(1_700_000_000).u32(250_000_000).text("map").u32(2);
        for (name, x) in [("ada", 1.5), ("bo", -2.25)] {
            m.text(name).f64(x).f64(x * 2.0).f64(0.0).f64(7.0).f64(8.0).u32(1).text("t");
        }
        let v = schema.decode(&m.0).unwrap();
        assert_eq!(v.at("header.frame_id"), Some(&Value::Text("map".into())));
        assert_eq!(v.at("header.stamp").and_then(Value::as_seconds), Some(1_700_000_000.0 + 250_000_000.0 * 1e-9));
        let people = v.field("people").and_then(Value::as_list).unwrap();
        assert_eq!(people.len(), 2);
        assert_eq!(people[1].field("name").and_then(Value::as_id).as_deref(), Some("bo"));
        assert_eq!(people[1].at("position.y").and_then(Value::as_f64), Some(-4.5));
        assert_eq!(people[0].field("extra").and_then(Value::as_list).map(<[_]>::len), Some(2));
        // Big-endian: the same values byte-swapped.
        let mut be = vec![0, 0, 0, 0];
        be.extend(0i32.to_be_bytes());
        be.extend(5u32.to_be_bytes());
        be.extend(1u32.to_be_bytes());
        be.push(0);
        be.extend([0; 3]);
        be.extend(0u32.to_be_bytes());
        assert_eq!(schema.decode(&be).unwrap().at("header.stamp").and_then(Value::as_seconds), Some(5e-9));
    }

    /// What cannot be read is named, never a panic: a cut message, a count beyond the
    /// bytes, an unknown type, a type that contains itself, another encapsulation.
    #[test]
    fn what_cannot_be_read_is_named() {
        let schema = Schema::parse("people_msgs/People", PEOPLE).unwrap();
        let mut m = Out::new();
        m.i32(0).u32(0).text("map").u32(1).text("ada").f64(1.0);
        let e = schema.decode(&m.0).unwrap_err();
        assert!(e.contains("ends early"), "{e}");
        let mut m = Out::new();
        m.i32(0).u32(0).text("map").u32(4_000_000_000);
        assert!(schema.decode(&m.0).unwrap_err().contains("items in"));
        assert!(schema.decode(&[0, 1]).unwrap_err().contains("no CDR header"));
        assert!(schema.decode(&[0, 3, 0, 0]).unwrap_err().contains("not plain CDR"));
        let e = Schema::parse("a/B", "c/D d").unwrap_err();
        assert!(e.contains("a/B uses c/D"), "{e}");
        let looped = Schema::parse("a/B", "B[] children\nuint8 x").unwrap();
        let mut deep = Out::new();
        for _ in 0..40 {
            deep.u32(1);
        }
        assert!(looped.decode(&deep.0).unwrap_err().contains("deeper than"));
        assert!(Schema::parse("a/B", "wstring w").unwrap_err().contains("wstring"));
    }

    /// Alignment counts from the payload's start, after the 4-byte header: a u8 then a
    /// u64 puts 7 bytes of padding between them; XCDR2 aligns 8-byte values to 4.
    #[test]
    fn alignment_counts_from_the_payload_start() {
        let schema = Schema::parse("a/B", "uint8 a\nuint64 b").unwrap();
        let mut m = Out::new();
        m.u8(9).u64(1 << 40);
        assert_eq!(m.0.len(), 4 + 16);
        let v = schema.decode(&m.0).unwrap();
        assert_eq!(v.field("b"), Some(&Value::UInt(1 << 40)));
        let mut x2 = vec![0, 7, 0, 0, 9, 0, 0, 0];
        x2.extend((1u64 << 40).to_le_bytes());
        assert_eq!(schema.decode(&x2).unwrap().field("b"), Some(&Value::UInt(1 << 40)));
    }
}
