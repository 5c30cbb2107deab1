//! Build script of `msg_types`: parses the LCM definitions in `msg_types/lcm/*.lcm` (the
//! subset of the LCM grammar this project uses) and writes the Rust types, their
//! encode/decode code and their lcm-gen-compatible fingerprints to `$OUT_DIR/generated.rs`,
//! which `src/generated.rs` includes.
//!
//! Supported: `package`, `struct`, members of the primitive types `int8_t`, `int16_t`,
//! `int32_t`, `int64_t`, `float`, `double`, `string`, `boolean`, `byte`, one-dimensional
//! arrays of fixed size (`x[3]`, at most 32 elements) or sized by an earlier integer member
//! (`x[n]`), and `const` declarations of the integer and float types. Comments (`//` and
//! `/* */`) directly above the `package`/`struct` line become the struct's doc comment;
//! comment lines directly above a member or const (lcm-gen's convention, so its Python and
//! C docs agree) and a comment at the end of its line become its doc comment; a member or
//! const without one gets a generated sentence naming it and its LCM type, so every
//! generated public item is documented. Anything else is a build error naming the file and
//! line. Each type's JSON Schema and a by-fingerprint decoder to JSON join the registry
//! (`JSON_SCHEMAS`, `decode_json_into`). Also generates the test-only types of `msg_types/lcm_test/*.lcm` into
//! `$OUT_DIR/generated_test.rs` (`msg_types::test_types`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

// The crate's JSON writer (no dependencies), for the JSON Schemas written here.
#[allow(dead_code)]
#[path = "src/json.rs"]
mod json;

fn main() {
    let manifest_dir =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    self_check();
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src/json.rs");
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    // The bus contract.
    let structs = parse_dir(&manifest_dir, "lcm");
    let out = out_dir.join("generated.rs");
    std::fs::write(&out, generate(&structs, "lcm", true))
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
    // Test-only types that exercise every supported construct (msg_types::test_types).
    let structs = parse_dir(&manifest_dir, "lcm_test");
    let out = out_dir.join("generated_test.rs");
    std::fs::write(&out, generate(&structs, "lcm_test", false))
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
}

/// Parses `msg_types/<sub>/*.lcm` in file-name order.
fn parse_dir(manifest_dir: &Path, sub: &str) -> Vec<Struct> {
    let dir = manifest_dir.join(sub);
    println!("cargo:rerun-if-changed={sub}");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "lcm"))
        .collect();
    files.sort();
    let mut structs = Vec::new();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        println!("cargo:rerun-if-changed={sub}/{name}");
        let text = std::fs::read_to_string(f)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", f.display()));
        match parse_file(&text, &format!("msg_types/{sub}/{name}")) {
            Ok(mut s) => structs.append(&mut s),
            Err(e) => panic!("{e}"),
        }
    }
    structs
}

// ---------------------------------------------------------------------------------------
// Model

#[derive(Debug, Clone)]
enum Dim {
    /// `x[5]`
    Const(usize, String),
    /// `x[n]`: the member `n`
    Var(String),
}

#[derive(Debug, Clone)]
struct Member {
    ty: String,
    name: String,
    dim: Option<Dim>,
    doc: Vec<String>,
}

#[derive(Debug, Clone)]
struct Const {
    ty: String,
    name: String,
    value: String,
    doc: Vec<String>,
}

#[derive(Debug, Clone)]
struct Struct {
    package: String,
    name: String,
    file: String,
    doc: Vec<String>,
    members: Vec<Member>,
    consts: Vec<Const>,
}

const PRIMITIVES: &[(&str, &str)] = &[
    ("int8_t", "i8"),
    ("int16_t", "i16"),
    ("int32_t", "i32"),
    ("int64_t", "i64"),
    ("float", "f32"),
    ("double", "f64"),
    ("string", "String"),
    ("boolean", "bool"),
    ("byte", "u8"),
];

fn rust_type(lcm: &str) -> Option<&'static str> {
    PRIMITIVES.iter().find(|(l, _)| *l == lcm).map(|(_, r)| *r)
}

// ---------------------------------------------------------------------------------------
// Lexer

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    Num(String),
    Punct(char),
}

struct Lexed {
    toks: Vec<(Tok, usize)>,
    /// comment text by line number (1-based)
    comments: BTreeMap<usize, Vec<String>>,
    /// lines that hold only a comment
    comment_only: std::collections::BTreeSet<usize>,
}

fn lex(text: &str, file: &str) -> Result<Lexed, String> {
    let chars: Vec<char> = text.chars().collect();
    let mut toks = Vec::new();
    let mut comments: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    let mut code_lines = std::collections::BTreeSet::new();
    let mut comment_lines = std::collections::BTreeSet::new();
    let mut i = 0;
    let mut line = 1;
    while i < chars.len() {
        let c = chars[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c.is_whitespace() {
            i += 1;
        } else if c == '/' && chars.get(i + 1) == Some(&'/') {
            let start = i + 2;
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
            let s: String = chars[start..i].iter().collect();
            comments.entry(line).or_default().push(s.trim().to_string());
            comment_lines.insert(line);
        } else if c == '/' && chars.get(i + 1) == Some(&'*') {
            i += 2;
            let mut cur = String::new();
            loop {
                if i >= chars.len() {
                    return Err(format!("{file}:{line}: unterminated /* comment"));
                }
                if chars[i] == '*' && chars.get(i + 1) == Some(&'/') {
                    i += 2;
                    break;
                }
                if chars[i] == '\n' {
                    let t = cur.trim().trim_start_matches('*').trim().to_string();
                    if !t.is_empty() {
                        comments.entry(line).or_default().push(t);
                    }
                    comment_lines.insert(line);
                    cur.clear();
                    line += 1;
                } else {
                    cur.push(chars[i]);
                }
                i += 1;
            }
            let t = cur.trim().trim_start_matches('*').trim().to_string();
            if !t.is_empty() {
                comments.entry(line).or_default().push(t);
            }
            comment_lines.insert(line);
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len()
                && (chars[i].is_ascii_alphanumeric() || chars[i] == '_' || chars[i] == '.')
            {
                i += 1;
            }
            toks.push((Tok::Ident(chars[start..i].iter().collect()), line));
            code_lines.insert(line);
        } else if c.is_ascii_digit()
            || ((c == '-' || c == '+')
                && chars
                    .get(i + 1)
                    .is_some_and(|d| d.is_ascii_digit() || *d == '.'))
            || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let start = i;
            i += 1;
            while i < chars.len()
                && (chars[i].is_ascii_alphanumeric()
                    || chars[i] == '.'
                    || ((chars[i] == '-' || chars[i] == '+') && matches!(chars[i - 1], 'e' | 'E')))
            {
                i += 1;
            }
            toks.push((Tok::Num(chars[start..i].iter().collect()), line));
            code_lines.insert(line);
        } else if "{}[];,=".contains(c) {
            toks.push((Tok::Punct(c), line));
            code_lines.insert(line);
            i += 1;
        } else {
            return Err(format!("{file}:{line}: unexpected character {c:?}"));
        }
    }
    let comment_only = comment_lines.difference(&code_lines).copied().collect();
    Ok(Lexed {
        toks,
        comments,
        comment_only,
    })
}

// ---------------------------------------------------------------------------------------
// Parser

struct Parser<'a> {
    lx: &'a Lexed,
    pos: usize,
    file: &'a str,
}

impl Parser<'_> {
    fn line(&self) -> usize {
        self.lx
            .toks
            .get(self.pos)
            .or(self.lx.toks.last())
            .map(|t| t.1)
            .unwrap_or(1)
    }
    fn err(&self, msg: &str) -> String {
        format!("{}:{}: {msg}", self.file, self.line())
    }
    fn peek(&self) -> Option<&Tok> {
        self.lx.toks.get(self.pos).map(|t| &t.0)
    }
    fn next(&mut self) -> Result<Tok, String> {
        let t = self
            .lx
            .toks
            .get(self.pos)
            .map(|t| t.0.clone())
            .ok_or_else(|| self.err("unexpected end of file"))?;
        self.pos += 1;
        Ok(t)
    }
    fn ident(&mut self, what: &str) -> Result<String, String> {
        match self.next()? {
            Tok::Ident(s) => Ok(s),
            t => {
                self.pos -= 1;
                Err(self.err(&format!("expected {what}, found {t:?}")))
            }
        }
    }
    fn punct(&mut self, c: char) -> Result<(), String> {
        match self.next()? {
            Tok::Punct(p) if p == c => Ok(()),
            t => {
                self.pos -= 1;
                Err(self.err(&format!("expected '{c}', found {t:?}")))
            }
        }
    }
    /// Trailing comment on `line`, or empty.
    fn doc_on(&self, line: usize) -> Vec<String> {
        self.lx.comments.get(&line).cloned().unwrap_or_default()
    }
    /// Comment-only lines directly above `line` (a blank line ends the block).
    fn doc_above(&self, line: usize) -> Vec<String> {
        let mut l = line;
        let mut out = Vec::new();
        while l > 1 && self.lx.comment_only.contains(&(l - 1)) {
            l -= 1;
            let mut c = self.lx.comments.get(&l).cloned().unwrap_or_default();
            c.extend(out);
            out = c;
        }
        out
    }
}

fn parse_file(text: &str, file: &str) -> Result<Vec<Struct>, String> {
    let lx = lex(text, file)?;
    let mut p = Parser {
        lx: &lx,
        pos: 0,
        file,
    };
    let mut package = String::new();
    let mut first_doc_line: Option<usize> = None;
    let mut out = Vec::new();
    while let Some(t) = p.peek().cloned() {
        let line = p.line();
        first_doc_line.get_or_insert(line);
        match t {
            Tok::Ident(k) if k == "package" => {
                p.pos += 1;
                package = p.ident("package name")?;
                p.punct(';')?;
            }
            Tok::Ident(k) if k == "struct" => {
                p.pos += 1;
                let name = p.ident("struct name")?;
                // Doc: comment lines above `struct`, or above the first token of the file.
                let mut doc = p.doc_above(line);
                if doc.is_empty() && out.is_empty() {
                    doc = p.doc_above(first_doc_line.unwrap_or(line));
                }
                p.punct('{')?;
                let mut s = Struct {
                    package: package.clone(),
                    name,
                    file: file.to_string(),
                    doc,
                    members: vec![],
                    consts: vec![],
                };
                parse_body(&mut p, &mut s)?;
                out.push(s);
            }
            t => return Err(p.err(&format!("expected 'package' or 'struct', found {t:?}"))),
        }
    }
    if out.is_empty() {
        return Err(format!("{file}: no struct"));
    }
    Ok(out)
}

fn parse_body(p: &mut Parser<'_>, s: &mut Struct) -> Result<(), String> {
    loop {
        match p.peek() {
            Some(Tok::Punct('}')) => {
                p.pos += 1;
                if p.peek() == Some(&Tok::Punct(';')) {
                    p.pos += 1;
                }
                break;
            }
            Some(Tok::Ident(k)) if k == "const" => {
                let above = p.doc_above(p.line());
                p.pos += 1;
                let ty = p.ident("const type")?;
                if rust_type(&ty).is_none() || ty == "string" || ty == "boolean" {
                    return Err(p.err(&format!("unsupported const type {ty}")));
                }
                loop {
                    let name = p.ident("const name")?;
                    p.punct('=')?;
                    let value = match p.next()? {
                        Tok::Num(v) => v,
                        t => return Err(p.err(&format!("expected a number, found {t:?}"))),
                    };
                    let line = p.lx.toks[p.pos - 1].1;
                    // Comment lines directly above the declaration, then one on its line.
                    let mut doc = above.clone();
                    doc.extend(p.doc_on(line));
                    check_const_value(&ty, &value).map_err(|e| p.err(&e))?;
                    s.consts.push(Const {
                        ty: ty.clone(),
                        name,
                        value,
                        doc,
                    });
                    match p.next()? {
                        Tok::Punct(',') => continue,
                        Tok::Punct(';') => break,
                        t => return Err(p.err(&format!("expected ',' or ';', found {t:?}"))),
                    }
                }
            }
            Some(Tok::Ident(_)) => {
                let above = p.doc_above(p.line());
                let ty = p.ident("type")?;
                if rust_type(&ty).is_none() {
                    return Err(p.err(&format!(
                        "unsupported member type {ty} (only primitive types are supported)"
                    )));
                }
                loop {
                    let name = p.ident("member name")?;
                    let mut dim = None;
                    if p.peek() == Some(&Tok::Punct('[')) {
                        p.pos += 1;
                        dim = Some(match p.next()? {
                            Tok::Num(n) => {
                                let v: usize = n
                                    .parse()
                                    .map_err(|_| p.err(&format!("bad array size {n}")))?;
                                if v > 32 {
                                    return Err(
                                        p.err("fixed-size arrays are limited to 32 elements")
                                    );
                                }
                                Dim::Const(v, n)
                            }
                            Tok::Ident(n) => {
                                let m =
                                    s.members.iter().find(|m| m.name == n).ok_or_else(|| {
                                        p.err(&format!("array size {n} is not an earlier member"))
                                    })?;
                                if !matches!(
                                    m.ty.as_str(),
                                    "int8_t" | "int16_t" | "int32_t" | "int64_t"
                                ) || m.dim.is_some()
                                {
                                    return Err(p.err(&format!(
                                        "array size {n} must be a scalar integer member"
                                    )));
                                }
                                Dim::Var(n)
                            }
                            t => return Err(p.err(&format!("expected an array size, found {t:?}"))),
                        });
                        p.punct(']')?;
                        if p.peek() == Some(&Tok::Punct('[')) {
                            return Err(p.err("multi-dimensional arrays are not supported"));
                        }
                    }
                    if s.members.iter().any(|m| m.name == name) {
                        return Err(p.err(&format!("duplicate member {name}")));
                    }
                    let line = p.lx.toks[p.pos.min(p.lx.toks.len() - 1)].1;
                    // Comment lines directly above the declaration, then one on its line.
                    let mut doc = above.clone();
                    doc.extend(p.doc_on(line));
                    s.members.push(Member {
                        ty: ty.clone(),
                        name,
                        dim,
                        doc,
                    });
                    match p.next()? {
                        Tok::Punct(',') => continue,
                        Tok::Punct(';') => break,
                        t => return Err(p.err(&format!("expected ',' or ';', found {t:?}"))),
                    }
                }
            }
            Some(t) => return Err(p.err(&format!("unexpected {t:?} in struct body"))),
            None => return Err(p.err("unexpected end of file in struct body")),
        }
    }
    Ok(())
}

fn check_const_value(ty: &str, v: &str) -> Result<(), String> {
    let ok = match ty {
        "int8_t" => v.parse::<i8>().is_ok(),
        "int16_t" => v.parse::<i16>().is_ok(),
        "int32_t" => v.parse::<i32>().is_ok(),
        "int64_t" => v.parse::<i64>().is_ok(),
        "byte" => v.parse::<u8>().is_ok(),
        "float" | "double" => v.parse::<f64>().is_ok(),
        _ => false,
    };
    if ok {
        Ok(())
    } else {
        Err(format!("const value {v} does not fit {ty}"))
    }
}

// ---------------------------------------------------------------------------------------
// Fingerprint: a port of lcm-gen's `lcm_struct_hash` (signed 64-bit arithmetic, chars as
// signed bytes), then the wire fingerprint = base hash rotated left by one.

fn hash_update(v: i64, c: i8) -> i64 {
    ((v << 8) ^ (v >> 55)).wrapping_add(i64::from(c))
}

fn hash_string_update(mut v: i64, s: &str) -> i64 {
    v = hash_update(v, s.len() as u8 as i8);
    for b in s.bytes() {
        v = hash_update(v, b as i8);
    }
    v
}

fn base_hash(s: &Struct) -> u64 {
    let mut v: i64 = 0x12345678;
    for m in &s.members {
        v = hash_string_update(v, &m.name);
        v = hash_string_update(v, &m.ty);
        match &m.dim {
            None => v = hash_update(v, 0),
            Some(d) => {
                v = hash_update(v, 1);
                let (mode, size) = match d {
                    Dim::Const(_, n) => (0, n.as_str()),
                    Dim::Var(n) => (1, n.as_str()),
                };
                v = hash_update(v, mode);
                v = hash_string_update(v, size);
            }
        }
    }
    v as u64
}

fn wire_fingerprint(base: u64) -> u64 {
    base.rotate_left(1)
}

// ---------------------------------------------------------------------------------------
// Code generation

fn camel(name: &str) -> String {
    let base = name.strip_suffix("_t").unwrap_or(name);
    base.split('_')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let mut c = p.chars();
            match c.next() {
                Some(f) => f.to_ascii_uppercase().to_string() + c.as_str(),
                None => String::new(),
            }
        })
        .collect()
}

fn doc_lines(out: &mut String, indent: &str, doc: &[String]) {
    for d in doc {
        if d.is_empty() {
            let _ = writeln!(out, "{indent}///");
        } else {
            let _ = writeln!(
                out,
                "{indent}/// {}",
                d.replace('[', "\\[").replace(']', "\\]")
            );
        }
    }
}

/// A member's doc lines: its comment from the `.lcm` file (or, without one, a sentence
/// naming the member and its LCM type `full`), then what an array length member sizes or
/// which member sizes a variable-length array.
fn member_doc(s: &Struct, full: &str, m: &Member) -> Vec<String> {
    let mut doc = if m.doc.is_empty() {
        vec![format!(
            "Member `{}` (`{}`) of LCM type `{full}`.",
            m.name, m.ty
        )]
    } else {
        m.doc.clone()
    };
    let sized: Vec<String> = s
        .members
        .iter()
        .filter(|a| matches!(&a.dim, Some(Dim::Var(n)) if *n == m.name))
        .map(|a| format!("`{}`", a.name))
        .collect();
    let note = match &m.dim {
        Some(Dim::Var(n)) => Some(format!(
            "Variable-length array: `{n}` elements go on the wire."
        )),
        None if !sized.is_empty() => Some(format!(
            "Array length member: the element count of {} on the wire.",
            sized.join(", ")
        )),
        _ => None,
    };
    if let Some(note) = note {
        doc.push(String::new());
        doc.push(note);
    }
    doc
}

fn rust_field_type(m: &Member) -> String {
    let t = rust_type(&m.ty).expect("checked");
    match &m.dim {
        None => t.to_string(),
        Some(Dim::Const(n, _)) => format!("[{t}; {n}]"),
        Some(Dim::Var(_)) => format!("Vec<{t}>"),
    }
}

fn rust_keyword_safe(name: &str) -> String {
    const KW: &[&str] = &[
        "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn",
        "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref",
        "return", "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use",
        "where", "while", "async", "await", "dyn", "abstract", "become", "box", "do", "final",
        "macro", "override", "priv", "typeof", "unsized", "virtual", "yield", "try", "gen",
    ];
    if KW.contains(&name) {
        format!("r#{name}")
    } else {
        name.to_string()
    }
}

/// The length member `n` as an `i64` expression.
fn count_expr(s: &Struct, n: &str) -> String {
    let is_i64 = s.members.iter().any(|m| m.name == n && m.ty == "int64_t");
    if is_i64 {
        format!("self.{}", rust_keyword_safe(n))
    } else {
        format!("i64::from(self.{})", rust_keyword_safe(n))
    }
}

fn sampler_call(ty: &str) -> &'static str {
    match ty {
        "int8_t" => "s.int8()",
        "int16_t" => "s.int16()",
        "int32_t" => "s.int32()",
        "int64_t" => "s.int64()",
        "float" => "s.float()",
        "double" => "s.double()",
        "string" => "s.string()",
        "boolean" => "s.boolean()",
        "byte" => "s.byte()",
        _ => unreachable!(),
    }
}

fn generate(structs: &[Struct], sub: &str, registry: bool) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "// Generated by msg_types/build.rs from msg_types/{sub}/*.lcm. Do not edit."
    );
    let _ = writeln!(o);
    for s in structs {
        gen_struct(&mut o, s);
    }
    if !registry {
        return o;
    }
    // Registry of all types.
    let _ = writeln!(
        o,
        "/// Every generated type: (LCM type name, wire fingerprint)."
    );
    let _ = writeln!(o, "pub const ALL_TYPES: &[(&str, u64)] = &[");
    for s in structs {
        let _ = writeln!(
            o,
            "    (<{} as crate::LcmMessage>::TYPE_NAME, <{} as crate::LcmMessage>::FINGERPRINT),",
            camel(&s.name),
            camel(&s.name)
        );
    }
    let _ = writeln!(o, "];");
    let _ = writeln!(o);
    gen_dynamic(&mut o, structs);
    o
}

/// The registry's by-fingerprint side: each type's JSON schema and a decoder to JSON that
/// picks the type by the fingerprint at the start of the bytes (for tools that read whatever
/// a log holds).
fn gen_dynamic(o: &mut String, structs: &[Struct]) {
    let _ = writeln!(
        o,
        "/// Every generated type: (LCM type name, JSON Schema of its [`LcmMessage::write_json`](crate::LcmMessage::write_json) output)."
    );
    let _ = writeln!(o, "pub const JSON_SCHEMAS: &[(&str, &str)] = &[");
    for s in structs {
        let full = format!("{}.{}", s.package, s.name);
        let _ = writeln!(o, "    ({full:?}, {:?}),", json_schema(s, &full));
    }
    let _ = writeln!(o, "];");
    let _ = writeln!(o);
    let _ = writeln!(
        o,
        "/// Decodes `buf` as the generated type its fingerprint names and appends the message's JSON to `out`; the type name, or `None` when the fingerprint is none of these types'. On a decode error `out` is unchanged."
    );
    let _ = writeln!(
        o,
        "pub fn decode_json_into(buf: &[u8], out: &mut String) -> Option<Result<&'static str, crate::DecodeError>> {{"
    );
    let _ = writeln!(o, "    use crate::LcmMessage as _;");
    let _ = writeln!(o, "    match crate::peek_fingerprint(buf)? {{");
    for s in structs {
        let r = camel(&s.name);
        let fp = wire_fingerprint(base_hash(s));
        let _ = writeln!(
            o,
            "        0x{fp:016x} => Some({r}::decode(buf).map(|m| {{ m.write_json(out); {r}::TYPE_NAME }})),"
        );
    }
    let _ = writeln!(o, "        _ => None,");
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o, "}}");
}

/// A JSON string literal of `s` (the crate's own JSON string writer).
fn json_str(s: &str) -> String {
    let mut out = String::new();
    json::string(&mut out, s);
    out
}

/// The JSON Schema of a type's `write_json` output: integers as integers, floats as numbers
/// or the strings `"NaN"`, `"Infinity"`, `"-Infinity"`, arrays of their element type, each
/// member described by its doc.
fn json_schema(s: &Struct, full: &str) -> String {
    let mut props = Vec::new();
    for m in &s.members {
        let elem = match m.ty.as_str() {
            "float" | "double" => r#"{"type":["number","string"]}"#,
            "string" => r#"{"type":"string"}"#,
            "boolean" => r#"{"type":"boolean"}"#,
            _ => r#"{"type":"integer"}"#,
        };
        let desc = json_str(&member_doc(s, full, m).join(" ").trim().replace("  ", " "));
        let body = match &m.dim {
            None => format!("{},\"description\":{desc}}}", &elem[..elem.len() - 1]),
            Some(_) => format!(r#"{{"type":"array","items":{elem},"description":{desc}}}"#),
        };
        props.push(format!("{}:{body}", json_str(&m.name)));
    }
    let required: Vec<String> = s.members.iter().map(|m| json_str(&m.name)).collect();
    format!(
        r#"{{"$schema":"https://json-schema.org/draft/2020-12/schema","title":{},"description":{},"type":"object","properties":{{{}}},"required":[{}]}}"#,
        json_str(full),
        json_str(&s.doc.join(" ")),
        props.join(","),
        required.join(",")
    )
}

fn gen_struct(o: &mut String, s: &Struct) {
    let rname = camel(&s.name);
    let full = format!("{}.{}", s.package, s.name);
    let full_dotless = if s.package.is_empty() {
        s.name.clone()
    } else {
        full.clone()
    };
    let base = base_hash(s);
    let fp = wire_fingerprint(base);
    let fields: Vec<(String, &Member)> = s
        .members
        .iter()
        .map(|m| (rust_keyword_safe(&m.name), m))
        .collect();

    // --- struct
    doc_lines(o, "", &s.doc);
    if !s.doc.is_empty() {
        let _ = writeln!(o, "///");
    }
    let _ = writeln!(
        o,
        "/// LCM type `{full_dotless}`, generated from `{}`.",
        s.file
    );
    let _ = writeln!(o, "#[derive(Debug, Clone, PartialEq, Default)]");
    let _ = writeln!(o, "pub struct {rname} {{");
    for (f, m) in &fields {
        doc_lines(o, "    ", &member_doc(s, &full_dotless, m));
        let _ = writeln!(o, "    pub {f}: {},", rust_field_type(m));
    }
    let _ = writeln!(o, "}}");
    let _ = writeln!(o);

    // --- consts and helpers
    let _ = writeln!(o, "impl {rname} {{");
    for c in &s.consts {
        if c.doc.is_empty() {
            let _ = writeln!(o, "    /// LCM const `{}` of `{full_dotless}`.", c.name);
        } else {
            doc_lines(o, "    ", &c.doc);
        }
        let t = rust_type(&c.ty).expect("checked");
        let v = if matches!(c.ty.as_str(), "float" | "double") && !c.value.contains(['.', 'e', 'E'])
        {
            format!("{}.0", c.value)
        } else {
            c.value.clone()
        };
        let _ = writeln!(o, "    pub const {}: {t} = {v};", c.name);
    }
    let _ = writeln!(
        o,
        "    /// The lcm-gen base hash (before the rotation that makes the wire fingerprint)."
    );
    let _ = writeln!(o, "    pub const BASE_HASH: u64 = 0x{base:016x};");
    let _ = writeln!(o);
    let var_arrays: Vec<&(String, &Member)> = fields
        .iter()
        .filter(|(_, m)| matches!(m.dim, Some(Dim::Var(_))))
        .collect();
    let _ = writeln!(o, "    /// True when every variable-length array holds exactly as many elements as its length member says.");
    let _ = writeln!(o, "    /// (Encoding writes the length member's count in any case: missing elements as zeros, surplus ones dropped.)");
    let _ = writeln!(o, "    pub fn lengths_consistent(&self) -> bool {{");
    if var_arrays.is_empty() {
        let _ = writeln!(o, "        true");
    } else {
        let conds: Vec<String> = var_arrays
            .iter()
            .map(|(f, m)| {
                let Some(Dim::Var(n)) = &m.dim else {
                    unreachable!()
                };
                format!(
                    "crate::wire::len_matches(self.{f}.len(), {})",
                    count_expr(s, n)
                )
            })
            .collect();
        let _ = writeln!(o, "        {}", conds.join("\n            && "));
    }
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o);

    // body length
    let _ = writeln!(o, "    fn body_len(&self) -> usize {{");
    let mut terms = Vec::new();
    for (f, m) in &fields {
        terms.push(match &m.dim {
            None => format!("crate::wire::Field::wire_len(&self.{f})"),
            Some(Dim::Const(..)) => format!("crate::wire::fixed_array_len(&self.{f})"),
            Some(Dim::Var(n)) => format!("crate::wire::array_len(&self.{f}, {})", count_expr(s, n)),
        });
    }
    if terms.is_empty() {
        terms.push("0".into());
    }
    let _ = writeln!(o, "        {}", terms.join("\n            + "));
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o);

    // encode body
    let _ = writeln!(o, "    fn encode_body(&self, out: &mut Vec<u8>) {{");
    for (f, m) in &fields {
        let _ = match &m.dim {
            None => writeln!(o, "        crate::wire::Field::put(&self.{f}, out);"),
            Some(Dim::Const(..)) => {
                writeln!(o, "        crate::wire::put_fixed_array(out, &self.{f});")
            }
            Some(Dim::Var(n)) => writeln!(
                o,
                "        crate::wire::put_array(out, &self.{f}, {});",
                count_expr(s, n)
            ),
        };
    }
    if fields.is_empty() {
        let _ = writeln!(o, "        let _ = out;");
    }
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o);

    // decode body
    let _ = writeln!(o, "    fn decode_body(&mut self, r: &mut crate::wire::Reader<'_>) -> Result<(), crate::DecodeError> {{");
    for (f, m) in &fields {
        let field = format!("\"{}.{}\"", s.name, m.name);
        let _ = match &m.dim {
            None => writeln!(
                o,
                "        crate::wire::Field::get_into(&mut self.{f}, r, {field})?;"
            ),
            Some(Dim::Const(..)) => writeln!(
                o,
                "        crate::wire::get_fixed_array_into(&mut self.{f}, r, {field})?;"
            ),
            Some(Dim::Var(n)) => writeln!(
                o,
                "        crate::wire::get_array_into(&mut self.{f}, r, {}, {field})?;",
                count_expr(s, n)
            ),
        };
    }
    if fields.is_empty() {
        let _ = writeln!(o, "        let _ = r;");
    }
    let _ = writeln!(o, "        Ok(())");
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o, "}}");
    let _ = writeln!(o);

    // --- LcmMessage
    let _ = writeln!(o, "impl crate::LcmMessage for {rname} {{");
    let _ = writeln!(o, "    const TYPE_NAME: &'static str = \"{full_dotless}\";");
    let _ = writeln!(o, "    const FINGERPRINT: u64 = 0x{fp:016x};");
    let _ = writeln!(o);
    let _ = writeln!(o, "    fn encoded_len(&self) -> usize {{");
    let _ = writeln!(o, "        8 + self.body_len()");
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o);
    let _ = writeln!(o, "    fn encode_into(&self, out: &mut Vec<u8>) {{");
    let _ = writeln!(o, "        out.reserve(self.encoded_len());");
    let _ = writeln!(
        o,
        "        out.extend_from_slice(&Self::FINGERPRINT.to_be_bytes());"
    );
    let _ = writeln!(o, "        self.encode_body(out);");
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o);
    let _ = writeln!(
        o,
        "    fn decode_into(&mut self, buf: &[u8]) -> Result<(), crate::DecodeError> {{"
    );
    let _ = writeln!(o, "        let mut r = crate::wire::Reader::new(buf);");
    let _ = writeln!(o, "        r.fingerprint(Self::FINGERPRINT)?;");
    let _ = writeln!(o, "        self.decode_body(&mut r)?;");
    let _ = writeln!(o, "        r.finish(Self::TYPE_NAME)");
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o);
    let _ = writeln!(o, "    fn write_json(&self, out: &mut String) {{");
    let _ = writeln!(
        o,
        "        let mut j = crate::json::ObjectWriter::new(out);"
    );
    for (f, m) in &fields {
        let _ = writeln!(o, "        j.field(\"{}\", &self.{f});", m.name);
    }
    let _ = writeln!(o, "        j.end();");
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o, "}}");
    let _ = writeln!(o);

    // --- Sample
    let _ = writeln!(o, "impl crate::sample::Sample for {rname} {{");
    let _ = writeln!(
        o,
        "    fn sample(s: &mut dyn crate::sample::Sampler) -> Self {{"
    );
    let counts: Vec<&str> = s
        .members
        .iter()
        .filter_map(|m| {
            if let Some(Dim::Var(n)) = &m.dim {
                Some(n.as_str())
            } else {
                None
            }
        })
        .collect();
    for (f, m) in &fields {
        let is_count = counts.contains(&m.name.as_str());
        let _ = match &m.dim {
            None if is_count => {
                let t = rust_type(&m.ty).unwrap();
                writeln!(o, "        let {}_len = s.len({t}::MAX as usize);", m.name)
                    .and_then(|_| writeln!(o, "        let {f} = {}_len as {t};", m.name))
            }
            None => writeln!(o, "        let {f} = {};", sampler_call(&m.ty)),
            Some(Dim::Const(n, _)) => {
                writeln!(
                    o,
                    "        let {f} = std::array::from_fn::<_, {n}, _>(|_| {});",
                    sampler_call(&m.ty)
                )
            }
            Some(Dim::Var(n)) => writeln!(
                o,
                "        let {f} = (0..{n}_len).map(|_| {}).collect();",
                sampler_call(&m.ty)
            ),
        };
    }
    let names: Vec<&str> = fields.iter().map(|(f, _)| f.as_str()).collect();
    let _ = writeln!(o, "        Self {{ {} }}", names.join(", "));
    let _ = writeln!(o, "    }}");
    let _ = writeln!(o, "}}");
    let _ = writeln!(o);
}

/// Self-check of the hash port against the example measured with lcm-gen 1.3.1 and 1.5.3,
/// and of where member docs come from (comment above, comment on the line, or generated).
fn self_check() {
    let s = parse_file(
        "package p; struct point_t { int64_t utime; int32_t n; float x[n]; }",
        "self-check",
    )
    .expect("self-check parses");
    assert_eq!(
        base_hash(&s[0]),
        0x9a6b08a36403c741,
        "lcm_struct_hash port is wrong"
    );
    assert_eq!(
        wire_fingerprint(base_hash(&s[0])),
        0x34d61146c8078e83,
        "fingerprint rotation is wrong"
    );
    let s = parse_file(
        "struct d_t {\n  // above\n  int8_t a;\n  int8_t b; // on the line\n  int8_t c;\n}",
        "self-check",
    )
    .expect("self-check parses");
    let docs: Vec<Vec<String>> = s[0]
        .members
        .iter()
        .map(|m| member_doc(&s[0], "d_t", m))
        .collect();
    assert_eq!(
        docs,
        [
            vec!["above".to_string()],
            vec!["on the line".to_string()],
            vec!["Member `c` (`int8_t`) of LCM type `d_t`.".to_string()],
        ],
        "member docs are attached wrongly"
    );
}
