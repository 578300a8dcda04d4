//! Temporal requirements over a run's signals: a small fragment of Signal Temporal Logic
//! with quantitative (robustness) semantics, for `[expect] require = ["always (clearance >=
//! 0.3)", "always (path_clear -> not brake)"]`. Documented in `docs/rules.md`.
//!
//! Grammar (lowest precedence first; `->` is right-associative):
//!
//! ```text
//! formula := or ( "->" formula )?
//! or      := and ( "or" and )*
//! and     := unary ( "and" unary )*
//! unary   := "not" unary | ("always" | "eventually") interval? unary | atom
//! interval:= "[" number "," number "]"          seconds after the sample, both ends in
//! atom    := "(" formula ")" | signal op number | signal      op: >= <= > <
//! ```
//!
//! Semantics on samples `x(t₀) … x(tₙ)` (the run's processed frames): `x >= c` is `x − c`,
//! `x <= c` is `c − x` (`>` and `<` the same); a boolean signal alone is `x − 0.5` (1 when
//! true: ±0.5, as `x >= 0.5`); `not` negates, `and` / `or` take the minimum / maximum, `a ->
//! b` is `max(−a, b)`; `always[a,b] φ` at `tᵢ` is the minimum of φ over the samples with
//! `tᵢ + a ≤ tⱼ ≤ tᵢ + b` (`eventually`: the maximum), without an interval over every sample
//! from `tᵢ` on — cut at the run's end, as an offline monitor (rtamt's discrete time) reads a
//! finished trace; over no sample at all `always` is +∞ and `eventually` −∞. A requirement
//! holds when its robustness at `t₀` is ≥ 0, and its robustness says by how much.
//!
//! Pure logic: no I/O.

/// The signals a requirement may name, each sampled on every processed frame.
pub const SIGNALS: [(&str, &str); 6] = [
    ("clearance", "distance from the robot to the nearest obstacle (m)"),
    ("speed", "robot speed (m/s)"),
    ("brake", "the controller decided to brake on this frame (boolean)"),
    ("in_path", "ground truth: an obstacle lies in the robot's path ahead (boolean)"),
    ("path_clear", "ground truth: none does, or is on its way into it (boolean): not braking is right"),
    (
        "depth_error",
        "the largest |object depth − true depth| of the in-path obstacles the detector read (m; 0 for none)",
    ),
];

/// A parsed requirement.
#[derive(Debug, Clone, PartialEq)]
pub enum Formula {
    /// `signal op value`, as `signal − value` (`sign` +1) or `value − signal` (−1).
    Compare {
        signal: usize,
        sign: f64,
        value: f64,
    },
    /// A boolean signal alone: `signal − 0.5`.
    Holds {
        signal: usize,
    },
    Not(Box<Formula>),
    And(Box<Formula>, Box<Formula>),
    Or(Box<Formula>, Box<Formula>),
    Implies(Box<Formula>, Box<Formula>),
    /// `always` / `eventually` over `[lo, hi]` seconds after each sample (hi may be ∞).
    Always {
        lo: f64,
        hi: f64,
        body: Box<Formula>,
    },
    Eventually {
        lo: f64,
        hi: f64,
        body: Box<Formula>,
    },
}

/// A requirement that does not parse: what is wrong, at which character of it (0-based).
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    pub at: usize,
    pub message: String,
}

/// The index of a signal in [`SIGNALS`].
fn signal(name: &str) -> Option<usize> {
    SIGNALS.iter().position(|(n, _)| *n == name)
}

/// Whether a signal is boolean (0 or 1).
pub fn is_boolean(signal: usize) -> bool {
    matches!(SIGNALS[signal].0, "brake" | "in_path" | "path_clear")
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Word(String),
    Number(f64),
    Op(&'static str),
}

fn tokens(text: &str) -> Result<Vec<(usize, Token)>, ParseError> {
    let mut out = vec![];
    let chars: Vec<(usize, char)> = text.char_indices().collect();
    let mut i = 0;
    while i < chars.len() {
        let (at, c) = chars[i];
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        let rest = &text[at..];
        if let Some(op) =
            [">=", "<=", "->", ">", "<", "(", ")", "[", "]", ","].into_iter().find(|o| rest.starts_with(o))
        {
            out.push((at, Token::Op(op)));
            i += op.chars().count();
        } else if c.is_ascii_digit() || c == '.' || c == '-' {
            let len = rest
                .find(|ch: char| !(ch.is_ascii_digit() || ch == '.' || ch == 'e' || ch == '-'))
                .unwrap_or(rest.len());
            let n = rest[..len.max(1)]
                .parse::<f64>()
                .map_err(|_| ParseError { at, message: format!("`{}` is not a number", &rest[..len.max(1)]) })?;
            out.push((at, Token::Number(n)));
            i += rest[..len.max(1)].chars().count();
        } else if c.is_alphabetic() || c == '_' {
            let len = rest.find(|ch: char| !(ch.is_alphanumeric() || ch == '_')).unwrap_or(rest.len());
            out.push((at, Token::Word(rest[..len].to_owned())));
            i += rest[..len].chars().count();
        } else {
            return Err(ParseError { at, message: format!("unexpected `{c}`") });
        }
    }
    Ok(out)
}

struct Parser {
    tokens: Vec<(usize, Token)>,
    next: usize,
    end: usize,
}

impl Parser {
    fn peek(&self) -> Option<&Token> {
        self.tokens.get(self.next).map(|(_, t)| t)
    }
    fn at(&self) -> usize {
        self.tokens.get(self.next).map_or(self.end, |(a, _)| *a)
    }
    fn error<T>(&self, message: String) -> Result<T, ParseError> {
        Err(ParseError { at: self.at(), message })
    }
    fn eat_op(&mut self, op: &str) -> bool {
        if matches!(self.peek(), Some(Token::Op(o)) if *o == op) {
            self.next += 1;
            return true;
        }
        false
    }
    fn eat_word(&mut self, w: &str) -> bool {
        if matches!(self.peek(), Some(Token::Word(x)) if x == w) {
            self.next += 1;
            return true;
        }
        false
    }
    fn expect_op(&mut self, op: &str) -> Result<(), ParseError> {
        if self.eat_op(op) { Ok(()) } else { self.error(format!("expected `{op}`")) }
    }
    fn number(&mut self) -> Result<f64, ParseError> {
        match self.peek() {
            Some(Token::Number(n)) => {
                let n = *n;
                self.next += 1;
                Ok(n)
            }
            _ => self.error("expected a number".into()),
        }
    }

    fn formula(&mut self) -> Result<Formula, ParseError> {
        let left = self.or()?;
        if self.eat_op("->") {
            return Ok(Formula::Implies(Box::new(left), Box::new(self.formula()?)));
        }
        Ok(left)
    }
    fn or(&mut self) -> Result<Formula, ParseError> {
        let mut f = self.and()?;
        while self.eat_word("or") {
            f = Formula::Or(Box::new(f), Box::new(self.and()?));
        }
        Ok(f)
    }
    fn and(&mut self) -> Result<Formula, ParseError> {
        let mut f = self.unary()?;
        while self.eat_word("and") {
            f = Formula::And(Box::new(f), Box::new(self.unary()?));
        }
        Ok(f)
    }
    fn unary(&mut self) -> Result<Formula, ParseError> {
        if self.eat_word("not") {
            return Ok(Formula::Not(Box::new(self.unary()?)));
        }
        for (word, always) in [("always", true), ("eventually", false)] {
            if self.eat_word(word) {
                let (lo, hi) = if self.eat_op("[") {
                    let at = self.at();
                    let lo = self.number()?;
                    self.expect_op(",")?;
                    let hi = self.number()?;
                    self.expect_op("]")?;
                    if !(0.0 <= lo && lo <= hi) {
                        return Err(ParseError {
                            at,
                            message: format!("interval [{lo}, {hi}]: needs 0 ≤ lo ≤ hi (s)"),
                        });
                    }
                    (lo, hi)
                } else {
                    (0.0, f64::INFINITY)
                };
                let body = Box::new(self.unary()?);
                return Ok(if always {
                    Formula::Always { lo, hi, body }
                } else {
                    Formula::Eventually { lo, hi, body }
                });
            }
        }
        self.atom()
    }
    fn atom(&mut self) -> Result<Formula, ParseError> {
        if self.eat_op("(") {
            let f = self.formula()?;
            self.expect_op(")")?;
            return Ok(f);
        }
        let at = self.at();
        let name = match self.peek() {
            Some(Token::Word(w)) => w.clone(),
            _ => return self.error("expected a signal, `not`, `always`, `eventually` or `(`".into()),
        };
        let Some(s) = signal(&name) else {
            let names: Vec<&str> = SIGNALS.iter().map(|(n, _)| *n).collect();
            let near = names
                .iter()
                .min_by_key(|n| strsim::levenshtein(n, &name))
                .filter(|n| strsim::levenshtein(n, &name) <= 2);
            let hint = near.map_or(String::new(), |n| format!("did you mean `{n}`? "));
            return Err(ParseError {
                at,
                message: format!("unknown signal `{name}`: {hint}the signals are {}", names.join(", ")),
            });
        };
        self.next += 1;
        for (op, sign) in [(">=", 1.0), (">", 1.0), ("<=", -1.0), ("<", -1.0)] {
            if self.eat_op(op) {
                let value = self.number()?;
                return Ok(Formula::Compare { signal: s, sign, value });
            }
        }
        if !is_boolean(s) {
            return Err(ParseError { at, message: format!("`{name}` is a number: compare it (`{name} >= 0.3`)") });
        }
        Ok(Formula::Holds { signal: s })
    }
}

impl std::str::FromStr for Formula {
    type Err = ParseError;
    fn from_str(text: &str) -> Result<Formula, ParseError> {
        let mut p = Parser { tokens: tokens(text)?, next: 0, end: text.len() };
        let f = p.formula()?;
        if p.next < p.tokens.len() {
            return p.error("unexpected text after the requirement".into());
        }
        Ok(f)
    }
}

/// A run's signals: sample times and, per signal of [`SIGNALS`], its values.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trace {
    pub time: Vec<f64>,
    /// `values[s][i]`: signal `s` at `time[i]` (booleans as 0 and 1).
    pub values: Vec<Vec<f64>>,
}

/// One sample of the signals, by name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub clearance: f64,
    pub speed: f64,
    pub brake: bool,
    pub in_path: bool,
    pub path_clear: bool,
    pub depth_error: f64,
}

impl Default for Trace {
    /// A trace of no samples yet (a row per signal).
    fn default() -> Trace {
        Trace { time: vec![], values: vec![vec![]; SIGNALS.len()] }
    }
}

impl Trace {
    /// Appends the sample taken at `time`.
    pub fn push(&mut self, time: f64, s: Sample) {
        let b = |x: bool| x as u8 as f64;
        // In `SIGNALS` order.
        let values = [s.clearance, s.speed, b(s.brake), b(s.in_path), b(s.path_clear), s.depth_error];
        self.time.push(time);
        self.values.iter_mut().zip(values).for_each(|(v, x)| v.push(x));
    }
}

impl Formula {
    /// Robustness at every sample of `trace`.
    pub fn robustness_all(&self, trace: &Trace) -> Vec<f64> {
        let n = trace.time.len();
        match self {
            Formula::Compare { signal, sign, value } => {
                trace.values[*signal].iter().map(|x| sign * (x - value)).collect()
            }
            Formula::Holds { signal } => trace.values[*signal].iter().map(|x| x - 0.5).collect(),
            Formula::Not(f) => f.robustness_all(trace).into_iter().map(|r| -r).collect(),
            Formula::And(a, b) => zip(a, b, trace, f64::min),
            Formula::Or(a, b) => zip(a, b, trace, f64::max),
            Formula::Implies(a, b) => zip(a, b, trace, |x, y| (-x).max(y)),
            Formula::Always { lo, hi, body } | Formula::Eventually { lo, hi, body } => {
                let always = matches!(self, Formula::Always { .. });
                let r = body.robustness_all(trace);
                (0..n)
                    .map(|i| {
                        let t = trace.time[i];
                        let window = (i..n).filter(|&j| {
                            let dt = trace.time[j] - t;
                            dt >= lo - 1e-9 && dt <= hi + 1e-9
                        });
                        if always {
                            window.map(|j| r[j]).fold(f64::INFINITY, f64::min)
                        } else {
                            window.map(|j| r[j]).fold(f64::NEG_INFINITY, f64::max)
                        }
                    })
                    .collect()
            }
        }
    }

    /// The requirement's robustness on `trace`: at its first sample (+∞ for an empty trace
    /// under `always`, as every unbounded claim over nothing).
    pub fn robustness(&self, trace: &Trace) -> f64 {
        self.robustness_all(trace).first().copied().unwrap_or(f64::INFINITY)
    }
}

fn zip(a: &Formula, b: &Formula, trace: &Trace, f: impl Fn(f64, f64) -> f64) -> Vec<f64> {
    a.robustness_all(trace).into_iter().zip(b.robustness_all(trace)).map(|(x, y)| f(x, y)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(clearance: &[f64], brake: &[f64], in_path: &[f64]) -> Trace {
        let n = clearance.len();
        let mut values = vec![vec![0.0; n]; SIGNALS.len()];
        values[0] = clearance.to_vec();
        values[2] = brake.to_vec();
        values[3] = in_path.to_vec();
        values[4] = in_path.iter().map(|p| 1.0 - p).collect();
        Trace { time: (0..n).map(|i| i as f64 * 0.05).collect(), values }
    }

    fn rho(text: &str, t: &Trace) -> f64 {
        text.parse::<Formula>().unwrap_or_else(|e| panic!("{text}: {e:?}")).robustness(t)
    }

    #[test]
    fn robustness_follows_the_quantitative_semantics() {
        let t = trace(&[5.0, 3.0, 1.0, 0.2], &[0.0, 0.0, 1.0, 1.0], &[0.0, 1.0, 1.0, 1.0]);
        assert!((rho("always (clearance >= 0.3)", &t) - -0.1).abs() < 1e-12);
        assert!((rho("eventually (clearance <= 1)", &t) - 0.8).abs() < 1e-12);
        // Bounded: the first 0.1 s (samples 0–2) only.
        assert!((rho("always[0, 0.1] clearance > 0.3", &t) - 0.7).abs() < 1e-12);
        // A boolean is ±0.5; an implication is max(−a, b).
        assert_eq!(rho("always (path_clear -> not brake)", &t), 0.5);
        assert_eq!(rho("eventually brake", &t), 0.5);
        assert_eq!(rho("not eventually brake", &t), -0.5);
        assert_eq!(rho("always (in_path -> brake)", &t), -0.5, "sample 1: in the path, no brake");
        assert!((rho("clearance >= 1 and speed <= 2", &t) - 2.0).abs() < 1e-12, "min(4, 2)");
        assert!((rho("clearance >= 9 or speed >= -1", &t) - 1.0).abs() < 1e-12, "max(−4, 1)");
        // Cut at the end of the run, as an offline monitor: the last sample's window is itself.
        let last: Vec<f64> = "always[0, 1] clearance >= 0.3".parse::<Formula>().unwrap().robustness_all(&t);
        assert!((last[3] - -0.1).abs() < 1e-12);
        // A window past the end: nothing to hold, vacuously true (always) or never met (eventually).
        let past: Vec<f64> = "always[0.5, 1] clearance >= 100".parse::<Formula>().unwrap().robustness_all(&t);
        assert!(past.iter().all(|r| r.is_infinite() && *r > 0.0));
    }

    #[test]
    fn a_bad_requirement_says_what_and_where() {
        let e = |text: &str| text.parse::<Formula>().unwrap_err();
        assert_eq!(e("always (clearence >= 0.3)").at, 8);
        assert!(
            e("always (clearence >= 0.3)")
                .message
                .starts_with("unknown signal `clearence`: did you mean `clearance`? the signals are clearance,"),
            "{:?}",
            e("always (clearence >= 0.3)")
        );
        assert_eq!(e("always (clearance >= )").message, "expected a number");
        assert_eq!(e("always (clearance >= 0.3").message, "expected `)`");
        assert_eq!(e("always[2, 1] brake").message, "interval [2, 1]: needs 0 ≤ lo ≤ hi (s)");
        assert_eq!(e("speed").message, "`speed` is a number: compare it (`speed >= 0.3`)");
        assert_eq!(e("brake brake").message, "unexpected text after the requirement");
        assert_eq!(e("brake & in_path").message, "unexpected `&`");
        // Precedence: `not` binds tightest, then and, or, ->.
        assert_eq!(
            "not brake and in_path or path_clear -> brake".parse::<Formula>().unwrap(),
            "(((not brake) and in_path) or path_clear) -> brake".parse::<Formula>().unwrap()
        );
    }
}
