//! Strict JSON request bodies: the server reads exactly what the OpenAPI document allows.
//!
//! A body goes through three steps, each with its own answer:
//!
//! 1. [`read`]: the bytes become a [`Value`] by a reader that refuses what `serde_json` lets
//!    through: data after the value (400), and the same key twice in one object, at any
//!    depth (422 naming the key's path). A number with an integral value (`114.0`, at most
//!    2^53 in magnitude) becomes an integer, as JSON Schema counts it one.
//! 2. [`check`]: the value is validated against the request's component schema in the
//!    generated document (compiled once per schema), so a limit the document states is the
//!    limit the server enforces. The first violation is a 422 whose `field` is the path of
//!    the offending value (`descriptors.landmarks[1]`, `options.k`) and whose detail says
//!    what is wrong in plain words.
//! 3. [`parse_value`]: the request struct is deserialised from the checked value; its own
//!    errors (should the two ever disagree) are 422 naming the field as well.
//!
//! Checks that depend on the stored meshes or on the configuration (`k` at most the mesh
//! allows, a landmark vertex that exists) stay in the routes, also 422 naming the field.

use std::cell::RefCell;
use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, Mutex, OnceLock};

use jsonschema::error::ValidationErrorKind;
use jsonschema::{ValidationError, Validator};
use serde::de::{self, DeserializeOwned, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};

use super::plain_serde_message;
use crate::service::problem::Problem;

/// Largest magnitude up to which every integer is exactly an `f64` (2^53).
const EXACT_INTEGER: f64 = 9_007_199_254_740_992.0;

/// Longest scalar shown in a detail; longer values are called "the value".
const SHOWN_CHARS: usize = 40;

/// Where a value sits in the body, as a chain to its parent (rendered only on error).
#[derive(Clone, Copy)]
enum Path<'a> {
    /// The body itself.
    Root,
    /// Member `key` of the object at the parent path.
    Key(&'a Path<'a>, &'a str),
    /// Item `index` of the array at the parent path.
    Index(&'a Path<'a>, usize),
}

impl fmt::Display for Path<'_> {
    /// `descriptors.landmarks[1][0]`; the body itself is the empty string.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Path::Root => Ok(()),
            Path::Key(Path::Root, k) => f.write_str(k),
            Path::Key(p, k) => write!(f, "{p}.{k}"),
            Path::Index(p, i) => write!(f, "{p}[{i}]"),
        }
    }
}

/// A refusal of the reader that is about the content, not the syntax (a duplicate key).
struct Refusal {
    field: String,
    reason: &'static str,
}

/// Reads one JSON value at `path`, recording a [`Refusal`] in `refusal`.
struct Reader<'p, 'r> {
    path: Path<'p>,
    refusal: &'r RefCell<Option<Refusal>>,
}

impl<'de> DeserializeSeed<'de> for Reader<'_, '_> {
    type Value = Value;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Reader<'_, '_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Ok(number(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
        loop {
            let reader =
                Reader { path: Path::Index(&self.path, items.len()), refusal: self.refusal };
            match seq.next_element_seed(reader)? {
                Some(v) => items.push(v),
                None => return Ok(Value::Array(items)),
            }
        }
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut members = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let here = Path::Key(&self.path, &key);
            if members.contains_key(&key) {
                let field = here.to_string();
                let reason = "the field appears more than once";
                *self.refusal.borrow_mut() = Some(Refusal { field, reason });
                return Err(de::Error::custom("duplicate field"));
            }
            let v = map.next_value_seed(Reader { path: here, refusal: self.refusal })?;
            members.insert(key, v);
        }
        Ok(Value::Object(members))
    }
}

/// `v` as a JSON number: an integer when it is integral and exact (|v| ≤ 2^53), else a float.
fn number(v: f64) -> Value {
    if v.fract() == 0.0 && v.abs() <= EXACT_INTEGER {
        if v >= 0.0 { Value::from(v as u64) } else { Value::from(v as i64) }
    } else {
        Number::from_f64(v).map_or(Value::Null, Value::Number)
    }
}

/// Reads a JSON body strictly: 400 for malformed JSON or data after the value, 422 (naming
/// the key, below `prefix`) for a key repeated in one object.
pub(crate) fn read(bytes: &[u8], prefix: &str) -> Result<Value, Problem> {
    let refusal = RefCell::new(None);
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let read = Reader { path: Path::Root, refusal: &refusal }
        .deserialize(&mut de)
        .and_then(|v| de.end().map(|()| v));
    match read {
        Ok(v) => Ok(v),
        Err(e) => match refusal.into_inner() {
            Some(r) => Err(named(join(prefix, &r.field), r.reason)),
            None => Err(Problem::bad_request(format!("malformed JSON: {e}"))),
        },
    }
}

/// `prefix.field` (`prefix` alone for the body itself, `field[i]` without a dot).
fn join(prefix: &str, field: &str) -> String {
    match (prefix.is_empty(), field.is_empty()) {
        (_, true) => prefix.to_owned(),
        (true, false) => field.to_owned(),
        (false, false) if field.starts_with('[') => format!("{prefix}{field}"),
        (false, false) => format!("{prefix}.{field}"),
    }
}

/// A 422 on `field` (`body` for the body itself) whose detail starts with the field.
fn named(field: String, message: &str) -> Problem {
    let field = if field.is_empty() { "body".to_owned() } else { field };
    Problem::invalid(field.clone(), format!("{field}: {message}"))
}

/// The generated document and the validators compiled from it, by component name.
struct Schemas {
    document: Value,
    compiled: Mutex<HashMap<String, Option<Arc<Validator>>>>,
}

fn schemas() -> &'static Schemas {
    static SCHEMAS: OnceLock<Schemas> = OnceLock::new();
    SCHEMAS.get_or_init(|| Schemas {
        document: serde_json::from_str(&crate::service::openapi_json()).unwrap_or(Value::Null),
        compiled: Mutex::new(HashMap::new()),
    })
}

/// The validator of component schema `name` (compiled on first use, then cached); `None`
/// when the document has no such schema.
fn validator(name: &str) -> Option<Arc<Validator>> {
    let s = schemas();
    let mut compiled = s.compiled.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(v) = compiled.get(name) {
        return v.clone();
    }
    let components = &s.document["components"];
    let v = if components["schemas"].get(name).is_some() {
        let root = serde_json::json!({
            "$ref": format!("#/components/schemas/{name}"),
            "components": components,
        });
        match jsonschema::validator_for(&root) {
            Ok(v) => Some(Arc::new(v)),
            Err(e) => {
                tracing::error!(target: "cfm::http", schema = name, error = %e, "schema does not compile");
                None
            }
        }
    } else {
        None
    };
    compiled.insert(name.to_owned(), v.clone());
    v
}

/// Validates `value` against component schema `schema`: the first violation is a 422 whose
/// field (below `prefix`) is the offending value's path.
pub(crate) fn check(schema: &str, value: &Value, prefix: &str) -> Result<(), Problem> {
    let Some(v) = validator(schema) else { return Ok(()) };
    match v.validate(value) {
        Ok(()) => Ok(()),
        Err(e) => Err(violation(&e, value, prefix)),
    }
}

/// The most telling error of `e`: inside `oneOf`/`anyOf`, the branch error that is not a
/// plain type mismatch (`null` or the documented values), the last branch otherwise.
fn innermost<'a>(e: &'a ValidationError<'a>) -> &'a ValidationError<'a> {
    let context = match e.kind() {
        ValidationErrorKind::OneOfNotValid { context } | ValidationErrorKind::AnyOf { context } => {
            context
        }
        _ => return e,
    };
    let branch = |pick: &dyn Fn(&ValidationError<'_>) -> bool| {
        context.iter().rev().find_map(|errors| errors.first().filter(|first| pick(first)))
    };
    let telling = branch(&|f| !matches!(f.kind(), ValidationErrorKind::Type { .. }))
        .or_else(|| branch(&|_| true));
    match telling {
        Some(inner) => innermost(inner),
        None => e,
    }
}

/// The field path (`a.b[2]`) of the JSON pointer `pointer` into `root`.
fn field_of(pointer: &str, root: &Value) -> String {
    let mut out = String::new();
    let mut at = Some(root);
    for raw in pointer.split('/').skip(1) {
        let seg = raw.replace("~1", "/").replace("~0", "~");
        match at {
            Some(Value::Array(items)) => {
                out.push_str(&format!("[{seg}]"));
                at = seg.parse::<usize>().ok().and_then(|i| items.get(i));
            }
            other => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(&seg);
                at = other.and_then(|v| v.get(&seg));
            }
        }
    }
    out
}

/// A name taken from the request, shortened for a detail.
fn short(s: &str) -> String {
    let mut out: String = s.chars().take(SHOWN_CHARS).collect();
    if s.chars().count() > SHOWN_CHARS {
        out.push('…');
    }
    out
}

/// The 422 of a schema violation.
fn violation(e: &ValidationError<'_>, root: &Value, prefix: &str) -> Problem {
    let e = innermost(e);
    let at = field_of(e.instance_path().as_str(), root);
    let (field, message) = match e.kind() {
        ValidationErrorKind::AdditionalProperties { unexpected }
        | ValidationErrorKind::UnevaluatedProperties { unexpected } => {
            let name = unexpected.first().map(|u| short(u)).unwrap_or_default();
            (join(&at, &name), "unknown field".to_owned())
        }
        ValidationErrorKind::Required { property } => {
            let name = property.as_str().map(short).unwrap_or_default();
            (join(&at, &name), "missing field".to_owned())
        }
        _ => {
            let shown = match e.instance().as_ref() {
                v @ (Value::Number(_) | Value::Bool(_) | Value::Null) => v.to_string(),
                Value::String(s) if s.chars().count() <= SHOWN_CHARS => {
                    Value::from(s.as_str()).to_string()
                }
                _ => "the value".to_owned(),
            };
            (at, e.masked_with(shown).to_string())
        }
    };
    named(join(prefix, &field), &message)
}

/// Deserialises `T` from a checked value: errors are 422 naming the field (below `prefix`).
pub(crate) fn parse_value<T: DeserializeOwned>(value: Value, prefix: &str) -> Result<T, Problem> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let path = if path == "." { String::new() } else { path };
        let msg = plain_serde_message(&e.into_inner().to_string());
        named(join(prefix, &path), &msg)
    })
}

/// [`read`], [`check`] against component schema `schema`, then [`parse_value`].
pub(crate) fn parse<T: DeserializeOwned>(
    bytes: &[u8],
    schema: &str,
    prefix: &str,
) -> Result<T, Problem> {
    let value = read(bytes, prefix)?;
    check(schema, &value, prefix)?;
    parse_value(value, prefix)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_ok(s: &str) -> Value {
        read(s.as_bytes(), "").unwrap()
    }

    #[test]
    fn integral_floats_become_integers() {
        assert_eq!(read_ok(r#"{"k": 114.0}"#), serde_json::json!({"k": 114}));
        assert_eq!(read_ok("-3.0"), serde_json::json!(-3));
        assert_eq!(read_ok("1e3"), serde_json::json!(1000));
        assert!(read_ok("114.5").is_f64());
        assert!(read_ok("1e300").is_f64());
    }

    #[test]
    fn trailing_data_is_malformed() {
        let p = read(br#"{"k": 1} x"#, "").unwrap_err();
        assert_eq!(p.status, 400);
        assert!(p.detail.contains("trailing characters"), "{}", p.detail);
        assert_eq!(read(b"{} {}", "").unwrap_err().status, 400);
        assert!(read(b" {} \n", "").is_ok());
    }

    #[test]
    fn duplicate_keys_are_named_at_any_depth() {
        let p = read(br#"{"k": 1, "k": 2}"#, "").unwrap_err();
        assert_eq!((p.status, p.field.as_deref()), (422, Some("k")));
        let p = read(br#"{"a": [{"b": {"c": 1, "c": 1}}]}"#, "").unwrap_err();
        assert_eq!(p.field.as_deref(), Some("a[0].b.c"));
        assert!(p.detail.starts_with("a[0].b.c: "), "{}", p.detail);
        let p = read(br#"{"k": 1, "k": 2}"#, "options").unwrap_err();
        assert_eq!(p.field.as_deref(), Some("options.k"));
    }

    #[test]
    fn pointers_become_field_paths() {
        let v = serde_json::json!({"a": {"b": [[0, 1], [2, 3]]}, "0": {"x": 1}});
        assert_eq!(field_of("/a/b/1/0", &v), "a.b[1][0]");
        assert_eq!(field_of("/0/x", &v), "0.x");
        assert_eq!(field_of("", &v), "");
        assert_eq!(join("options", "[0]"), "options[0]");
        assert_eq!(join("options", ""), "options");
        assert_eq!(join("", "k"), "k");
    }
}
