//! The pbrt-v4 tokenizer: quoted strings, numbers and words, `[` and `]`, `#` comments to the
//! end of the line, read from a buffered stream one token at a time, each with its line and
//! column for errors. Files of hundreds of megabytes of inline meshes are never held whole.

use std::io::BufRead;

/// One token.
#[derive(Clone, Debug, PartialEq)]
pub enum Token {
    /// A quoted string, escapes resolved.
    Str(String),
    /// A bare word: a directive name, a number, `true`/`false`.
    Word(String),
    /// `[`.
    Open,
    /// `]`.
    Close,
}

/// Where a token starts: 1-based line and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct At {
    /// Line.
    pub line: u32,
    /// Column, in bytes.
    pub column: u32,
}

impl std::fmt::Display for At {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// The token stream of one file.
pub struct Tokens<R> {
    r: R,
    line: u32,
    column: u32,
    peeked: Option<(Token, At)>,
}

/// Longest token accepted: a guard against a file that is not text.
const MAX_TOKEN: usize = 1 << 16;

impl<R: BufRead> Tokens<R> {
    /// Tokens of `r`.
    pub fn new(r: R) -> Tokens<R> {
        Tokens {
            r,
            line: 1,
            column: 1,
            peeked: None,
        }
    }

    fn peek_byte(&mut self) -> Result<Option<u8>, String> {
        let buf = self.r.fill_buf().map_err(|e| format!("cannot read: {e}"))?;
        Ok(buf.first().copied())
    }

    fn bump(&mut self) -> Result<Option<u8>, String> {
        let b = self.peek_byte()?;
        if let Some(b) = b {
            self.r.consume(1);
            if b == b'\n' {
                self.line += 1;
                self.column = 1;
            } else {
                self.column += 1;
            }
        }
        Ok(b)
    }

    fn here(&self) -> At {
        At {
            line: self.line,
            column: self.column,
        }
    }

    /// The next token without taking it.
    pub fn peek(&mut self) -> Result<Option<&(Token, At)>, String> {
        if self.peeked.is_none() {
            self.peeked = self.read()?;
        }
        Ok(self.peeked.as_ref())
    }

    /// The next token, or `None` at the end of the file.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Result<Option<(Token, At)>, String> {
        match self.peeked.take() {
            Some(t) => Ok(Some(t)),
            None => self.read(),
        }
    }

    fn read(&mut self) -> Result<Option<(Token, At)>, String> {
        loop {
            let Some(b) = self.peek_byte()? else {
                return Ok(None);
            };
            if b.is_ascii_whitespace() {
                self.bump()?;
            } else if b == b'#' {
                while let Some(b) = self.bump()? {
                    if b == b'\n' {
                        break;
                    }
                }
            } else {
                break;
            }
        }
        let at = self.here();
        let b = self.bump()?.expect("peeked");
        let token = match b {
            b'[' => Token::Open,
            b']' => Token::Close,
            b'"' => {
                let mut s = Vec::new();
                loop {
                    let Some(c) = self.bump()? else {
                        return Err(format!("{at}: the string never ends (no closing quote)"));
                    };
                    match c {
                        b'"' => break,
                        b'\n' => {
                            return Err(format!("{at}: a newline inside a string"));
                        }
                        b'\\' => {
                            let e = self.bump()?.ok_or_else(|| {
                                format!("{at}: the string never ends (no closing quote)")
                            })?;
                            s.push(match e {
                                b'n' => b'\n',
                                b't' => b'\t',
                                b'r' => b'\r',
                                b'b' => 8,
                                b'f' => 12,
                                other => other,
                            });
                        }
                        c => s.push(c),
                    }
                    if s.len() > MAX_TOKEN {
                        return Err(format!("{at}: a string longer than 64 KiB"));
                    }
                }
                Token::Str(
                    String::from_utf8(s)
                        .map_err(|_| format!("{at}: a string that is not UTF-8"))?,
                )
            }
            b if b.is_ascii_graphic() => {
                let mut s = vec![b];
                while let Some(c) = self.peek_byte()? {
                    if c.is_ascii_whitespace() || matches!(c, b'"' | b'[' | b']' | b'#') {
                        break;
                    }
                    self.bump()?;
                    s.push(c);
                    if s.len() > MAX_TOKEN {
                        return Err(format!("{at}: a word longer than 64 KiB"));
                    }
                }
                Token::Word(String::from_utf8(s).map_err(|_| format!("{at}: not text"))?)
            }
            other => {
                return Err(format!(
                    "{at}: unexpected byte 0x{other:02x} (a pbrt file is text)"
                ))
            }
        };
        Ok(Some((token, at)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(text: &str) -> Result<Vec<(Token, At)>, String> {
        let mut t = Tokens::new(text.as_bytes());
        let mut out = Vec::new();
        while let Some(tok) = t.next()? {
            out.push(tok);
        }
        Ok(out)
    }

    #[test]
    fn tokens_carry_their_position_and_strings_their_escapes() {
        let toks = all("Shape \"trianglemesh\" # a comment [ignored\n  \"point3 P\" [0 -1.5e2 3]\n\"a\\\"b\\n\"").unwrap();
        let words: Vec<&Token> = toks.iter().map(|(t, _)| t).collect();
        assert_eq!(
            words,
            [
                &Token::Word("Shape".into()),
                &Token::Str("trianglemesh".into()),
                &Token::Str("point3 P".into()),
                &Token::Open,
                &Token::Word("0".into()),
                &Token::Word("-1.5e2".into()),
                &Token::Word("3".into()),
                &Token::Close,
                &Token::Str("a\"b\n".into()),
            ]
        );
        assert_eq!(toks[2].1, At { line: 2, column: 3 });
        assert_eq!(toks[8].1, At { line: 3, column: 1 });
    }

    #[test]
    fn bad_text_is_refused_with_its_position() {
        let e = all("Shape \"trianglemesh").unwrap_err();
        assert!(e.contains("line 1, column 7: the string never ends"), "{e}");
        let e = all("Shape\n  \"a\nb\"").unwrap_err();
        assert!(
            e.contains("line 2, column 3: a newline inside a string"),
            "{e}"
        );
        let e = all("Shape \x01").unwrap_err();
        assert!(e.contains("line 1, column 7: unexpected byte 0x01"), "{e}");
    }
}
