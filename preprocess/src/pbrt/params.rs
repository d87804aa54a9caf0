//! A directive's parameter list (`"float fov" 45 "rgb L" [1 1 1]`): typed values by name,
//! with the position of each for errors, and a record of which were read, so that the
//! importer can warn about those it ignored.

use super::tokens::{At, Token, Tokens};
use std::cell::Cell;
use std::io::BufRead;

/// A parameter's values.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// Numbers (every numeric type: integer, float, point, vector, normal, rgb, ...).
    Num(Vec<f64>),
    /// Strings (string, texture, and a spectrum given by name).
    Str(Vec<String>),
    /// Booleans.
    Bool(Vec<bool>),
}

/// One parameter.
#[derive(Debug)]
pub struct Param {
    /// Its declared type (`float`, `point3`, `rgb`, ...).
    pub ty: String,
    /// Its name.
    pub name: String,
    /// Its values.
    pub values: Values,
    /// Where its declaration is.
    pub at: At,
    used: Cell<bool>,
}

/// A spectrum-valued parameter.
#[derive(Clone, Debug, PartialEq)]
pub enum Spectrum {
    /// Linear RGB in the film's colour space.
    Rgb([f32; 3]),
    /// A blackbody of this temperature in kelvin, normalized (pbrt-v4 normalizes its luminance).
    Blackbody(f32),
    /// A named spectrum (`metal-Cu-eta`, ...) or sampled wavelengths.
    Other(String),
    /// A texture, by name.
    Texture(String),
}

/// A directive's parameters.
#[derive(Debug, Default)]
pub struct Params(pub Vec<Param>);

const TYPES: &[&str] = &[
    "integer",
    "float",
    "point2",
    "vector2",
    "point3",
    "vector3",
    "normal3",
    "normal",
    "point",
    "vector",
    "color",
    "rgb",
    "spectrum",
    "blackbody",
    "bool",
    "string",
    "texture",
];

impl Params {
    /// Reads parameters while the next token is a quoted declaration.
    pub fn read<R: BufRead>(t: &mut Tokens<R>) -> Result<Params, String> {
        let mut out = Vec::new();
        while let Some((Token::Str(_), _)) = t.peek()? {
            let Some((Token::Str(decl), at)) = t.next()? else {
                unreachable!("peeked");
            };
            let mut words = decl.split_whitespace();
            let (Some(ty), Some(name), None) = (words.next(), words.next(), words.next()) else {
                return Err(format!(
                    "{at}: {decl:?} is not a parameter declaration (\"TYPE NAME\")"
                ));
            };
            if !TYPES.contains(&ty) {
                return Err(format!("{at}: unknown parameter type {ty:?} in {decl:?}"));
            }
            let mut raw: Vec<(Token, At)> = Vec::new();
            match t.next()? {
                Some((Token::Open, _)) => loop {
                    match t.next()? {
                        Some((Token::Close, _)) => break,
                        Some((Token::Open, a)) => return Err(format!("{a}: a '[' inside a list")),
                        Some(tok) => raw.push(tok),
                        None => return Err(format!("{at}: the list of {name:?} never ends")),
                    }
                },
                Some(tok @ (Token::Word(_) | Token::Str(_), _)) => raw.push(tok),
                Some((Token::Close, a)) => return Err(format!("{a}: a ']' without its '['")),
                None => return Err(format!("{at}: {name:?} has no value")),
            }
            let values = match ty {
                "string" | "texture" => Values::Str(
                    raw.into_iter()
                        .map(|(t, a)| match t {
                            Token::Str(s) => Ok(s),
                            _ => Err(format!("{a}: {name:?} takes quoted strings")),
                        })
                        .collect::<Result<_, _>>()?,
                ),
                "bool" => Values::Bool(
                    raw.into_iter()
                        .map(|(t, a)| match t {
                            Token::Str(s) | Token::Word(s) if s == "true" => Ok(true),
                            Token::Str(s) | Token::Word(s) if s == "false" => Ok(false),
                            _ => Err(format!("{a}: {name:?} takes true or false")),
                        })
                        .collect::<Result<_, _>>()?,
                ),
                "spectrum" if matches!(raw.first(), Some((Token::Str(_), _))) => Values::Str(
                    raw.into_iter()
                        .map(|(t, a)| match t {
                            Token::Str(s) => Ok(s),
                            _ => Err(format!("{a}: {name:?} mixes a name and numbers")),
                        })
                        .collect::<Result<_, _>>()?,
                ),
                _ => {
                    let mut nums = Vec::with_capacity(raw.len());
                    for (tok, a) in raw {
                        let Token::Word(w) = tok else {
                            return Err(format!("{a}: {name:?} ({ty}) takes numbers"));
                        };
                        let v: f64 = w
                            .parse()
                            .map_err(|_| format!("{a}: {w:?} is not a number ({name:?})"))?;
                        if !v.is_finite() {
                            return Err(format!("{a}: {w:?} is not finite ({name:?})"));
                        }
                        if ty == "integer" && v.fract() != 0.0 {
                            return Err(format!("{a}: {w:?} is not an integer ({name:?})"));
                        }
                        nums.push(v);
                    }
                    Values::Num(nums)
                }
            };
            out.push(Param {
                ty: ty.to_owned(),
                name: name.to_owned(),
                values,
                at,
                used: Cell::new(false),
            });
        }
        Ok(Params(out))
    }

    fn find(&self, name: &str) -> Option<&Param> {
        let p = self.0.iter().rev().find(|p| p.name == name)?;
        p.used.set(true);
        Some(p)
    }

    /// The numbers of `name`, if given as numbers.
    pub fn nums(&self, name: &str) -> Result<Option<&[f64]>, String> {
        match self.find(name) {
            None => Ok(None),
            Some(Param {
                values: Values::Num(v),
                ..
            }) => Ok(Some(v)),
            Some(p) => Err(format!("{}: {name:?} must be numbers", p.at)),
        }
    }

    /// One number, or `default`.
    pub fn float(&self, name: &str, default: f32) -> Result<f32, String> {
        match self.nums(name)? {
            None => Ok(default),
            Some([v]) => Ok(*v as f32),
            Some(v) => Err(format!(
                "{}: {name:?} takes one number, not {}",
                self.find(name).expect("found").at,
                v.len()
            )),
        }
    }

    /// One integer, or `default`; `Err` for a number with a fraction.
    pub fn int(&self, name: &str, default: i64) -> Result<i64, String> {
        match self.nums(name)? {
            None => Ok(default),
            Some([v]) if v.fract() == 0.0 && v.abs() < 9.0e15 => Ok(*v as i64),
            Some([v]) => Err(format!(
                "{}: {name:?} must be an integer, not {v}",
                self.find(name).expect("found").at
            )),
            Some(v) => Err(format!(
                "{}: {name:?} takes one number, not {}",
                self.find(name).expect("found").at,
                v.len()
            )),
        }
    }

    /// One string, or `None`.
    pub fn string(&self, name: &str) -> Result<Option<&str>, String> {
        match self.find(name) {
            None => Ok(None),
            Some(Param {
                values: Values::Str(v),
                ..
            }) if v.len() == 1 => Ok(Some(&v[0])),
            Some(p) => Err(format!("{}: {name:?} takes one string", p.at)),
        }
    }

    /// One boolean, or `default`.
    pub fn bool(&self, name: &str, default: bool) -> Result<bool, String> {
        match self.find(name) {
            None => Ok(default),
            Some(Param {
                values: Values::Bool(v),
                ..
            }) if v.len() == 1 => Ok(v[0]),
            Some(p) => Err(format!("{}: {name:?} takes one true or false", p.at)),
        }
    }

    /// A spectrum or a texture reference, or `None`.
    pub fn spectrum(&self, name: &str) -> Result<Option<Spectrum>, String> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        let bad = |what: &str| Err(format!("{}: {name:?} ({}) {what}", p.at, p.ty));
        Ok(Some(match (&p.ty[..], &p.values) {
            ("rgb" | "color", Values::Num(v)) if v.len() == 3 => {
                Spectrum::Rgb([v[0] as f32, v[1] as f32, v[2] as f32])
            }
            ("rgb" | "color", _) => return bad("takes three numbers"),
            ("blackbody", Values::Num(v)) if v.len() == 1 && v[0] > 0.0 => {
                Spectrum::Blackbody(v[0] as f32)
            }
            ("blackbody", _) => return bad("takes one positive temperature"),
            ("float", Values::Num(v)) if v.len() == 1 => Spectrum::Rgb([v[0] as f32; 3]),
            ("spectrum", Values::Str(v)) if v.len() == 1 => Spectrum::Other(v[0].clone()),
            ("spectrum", Values::Num(v)) if v.len() >= 2 && v.len() % 2 == 0 => {
                Spectrum::Other(format!("{} sampled wavelengths", v.len() / 2))
            }
            ("texture", Values::Str(v)) if v.len() == 1 => Spectrum::Texture(v[0].clone()),
            _ => return bad("is not a spectrum this importer reads"),
        }))
    }

    /// The parameters no accessor asked for.
    pub fn unused(&self) -> impl Iterator<Item = &Param> {
        self.0.iter().filter(|p| !p.used.get())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(text: &str) -> Result<Params, String> {
        Params::read(&mut Tokens::new(text.as_bytes()))
    }

    #[test]
    fn values_are_read_by_name_and_type() {
        let p = params(
            "\"float fov\" 45 \"rgb L\" [1 0.5 0.25] \"bool twosided\" \"true\" \
             \"string filename\" [\"a.ply\"] \"integer indices\" [0 1 2] \"blackbody I\" 3000",
        )
        .unwrap();
        assert_eq!(p.float("fov", 90.0), Ok(45.0));
        assert_eq!(p.float("lensradius", 0.0), Ok(0.0));
        assert_eq!(p.spectrum("L"), Ok(Some(Spectrum::Rgb([1.0, 0.5, 0.25]))));
        assert_eq!(p.bool("twosided", false), Ok(true));
        assert_eq!(p.string("filename"), Ok(Some("a.ply")));
        assert_eq!(p.nums("indices"), Ok(Some(&[0.0, 1.0, 2.0][..])));
        assert_eq!(
            p.unused().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["I"]
        );
    }

    #[test]
    fn malformed_parameters_are_refused_with_their_position() {
        for (text, want) in [
            (
                "\"float\" 1",
                "line 1, column 1: \"float\" is not a parameter declaration",
            ),
            ("\"quat q\" 1", "unknown parameter type \"quat\""),
            ("\"float a\" [1 2", "the list of \"a\" never ends"),
            (
                "\"float a\" [1 x]",
                "line 1, column 14: \"x\" is not a number",
            ),
            ("\"integer a\" 1.5", "\"1.5\" is not an integer"),
            ("\"bool a\" 1", "takes true or false"),
            ("\"float a\"", "\"a\" has no value"),
        ] {
            let e = params(text).unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
        let p = params("\"float fov\" [1 2]").unwrap();
        assert!(p
            .float("fov", 0.0)
            .unwrap_err()
            .contains("takes one number, not 2"));
    }
}
