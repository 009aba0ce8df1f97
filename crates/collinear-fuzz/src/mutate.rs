//! The deterministic mutation engine: a seeded PRNG and byte-, token- and line-level mutations
//! of text and binary inputs, some of them (deep nesting, huge numbers) gated by a [`Profile`].

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Mutation classes that a [`Profile`] can switch off, because they are known to crash a reader
/// in a way a process cannot survive (stack overflow, allocation failure).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Class {
    /// Numbers of magnitude 2^16 and more (2^32, 2^64 - 1, 1e308, long digit strings).
    HugeNumbers,
    /// Nesting deeper than [`SHALLOW_NESTING`] levels (up to ~200 KB of openers).
    DeepNesting,
}

impl Class {
    /// The class's name as the fuzz binary's options and the docs spell it.
    pub fn name(self) -> &'static str {
        match self {
            Class::HugeNumbers => "huge-numbers",
            Class::DeepNesting => "deep-nesting",
        }
    }
}

/// The deepest nesting a profile without [`Class::DeepNesting`] produces.
pub const SHALLOW_NESTING: usize = 24;

/// What the mutator may produce.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Produce numbers of [`Class::HugeNumbers`].
    pub huge_numbers: bool,
    /// Produce nesting of [`Class::DeepNesting`].
    pub deep_nesting: bool,
    /// Inputs are cut to this many bytes (after all mutations).
    pub max_len: usize,
    /// At most this many mutations are stacked on one corpus file.
    pub max_stack: usize,
}

impl Profile {
    /// Everything on: the long run in child processes.
    pub fn full() -> Profile {
        Profile {
            huge_numbers: true,
            deep_nesting: true,
            max_len: 1 << 20,
            max_stack: 6,
        }
    }

    /// The full profile less the given classes.
    pub fn without(classes: &[Class]) -> Profile {
        let mut p = Profile::full();
        for c in classes {
            match c {
                Class::HugeNumbers => p.huge_numbers = false,
                Class::DeepNesting => p.deep_nesting = false,
            }
        }
        p
    }
}

/// How a format nests: the opener written N times (and the closer, when it has one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Nest {
    pub open: &'static str,
    pub close: &'static str,
    /// Each level is indented one more step (YAML block nesting); `open` is then one line.
    pub indented: bool,
}

/// The nestings every text target tries: JSON/YAML flow sequences, JSON objects, XML elements.
pub const COMMON_NESTS: &[Nest] = &[
    Nest {
        open: "[",
        close: "]",
        indented: false,
    },
    Nest {
        open: "{\"a\":",
        close: "}",
        indented: false,
    },
    Nest {
        open: "<a>",
        close: "</a>",
        indented: false,
    },
];

/// Small values that every profile may put in place of a number.
const SMALL_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-1",
    "1",
    "2",
    "3",
    "-2147483648",
    "255",
    "256",
    "1000",
    "0.0",
    "-0.0",
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    ".nan",
    ".inf",
    "-.inf",
    "1e-320",
    "5e-324",
    "-5e-324",
    "1e",
    "1e+",
    "--1",
    "0x10",
    "1.5",
    "",
];

/// Values of [`Class::HugeNumbers`].
const HUGE_NUMBERS: &[&str] = &[
    "65535",
    "65536",
    "100000",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e309",
    "1e400",
];

/// Bytes that matter to some format's syntax.
const INTERESTING_BYTES: &[u8] = b"\0\x7f\x80\xff\"',:;\n\r\t []{}()<>/\\-+.eE#!&*%=x0123456789mM";

/// Sequences that are not UTF-8, or are unusual UTF-8.
const ODD_BYTES: &[&[u8]] = &[
    b"\xff\xfe",
    b"\xc3",
    b"\xed\xa0\x80",
    b"\xc0\x80",
    b"\xf4\x90\x80\x80",
    b"\xe2\x80\xae",
    b"\xef\xbf\xbd",
    b"\xc2\xa0",
    b"\0",
];

const BOM: &[u8] = b"\xef\xbb\xbf";

/// A splitmix64 step: the per-input seeds are derived with it, so input `i` of a run is
/// generated without the inputs before it.
pub fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// A stable hash of a name (FNV-1a), to give each target its own stream of inputs.
pub fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Mutates corpus files of one format.
pub struct Mutator<'a> {
    rng: StdRng,
    corpus: &'a [Vec<u8>],
    dictionary: &'a [&'a str],
    nests: &'a [Nest],
    profile: &'a Profile,
}

impl<'a> Mutator<'a> {
    pub fn new(
        seed: u64,
        corpus: &'a [Vec<u8>],
        dictionary: &'a [&'a str],
        nests: &'a [Nest],
        profile: &'a Profile,
    ) -> Self {
        Mutator {
            rng: StdRng::seed_from_u64(seed),
            corpus,
            dictionary,
            nests,
            profile,
        }
    }

    /// One input: a corpus file (empty when there is none) with 1 to `max_stack` mutations.
    pub fn generate(&mut self) -> Vec<u8> {
        let mut data = if self.corpus.is_empty() {
            Vec::new()
        } else {
            self.corpus[self.rng.random_range(0..self.corpus.len())].clone()
        };
        // 1 mutation half the time, 2 a quarter, ...: most inputs stay near a valid file.
        let mut stack = 1;
        while stack < self.profile.max_stack && self.rng.random_bool(0.5) {
            stack += 1;
        }
        for _ in 0..stack {
            self.mutate(&mut data);
        }
        data.truncate(self.profile.max_len);
        data
    }

    fn pos(&mut self, data: &[u8]) -> usize {
        self.rng.random_range(0..=data.len())
    }

    fn range(&mut self, data: &[u8]) -> (usize, usize) {
        let a = self.pos(data);
        let max = (data.len() - a).min(64);
        let b = a + self.rng.random_range(0..=max);
        (a, b)
    }

    fn number(&mut self) -> String {
        let huge = self.profile.huge_numbers && self.rng.random_bool(0.4);
        if huge {
            if self.rng.random_bool(0.15) {
                let n = self.rng.random_range(20..400);
                return "9".repeat(n);
            }
            HUGE_NUMBERS[self.rng.random_range(0..HUGE_NUMBERS.len())].to_string()
        } else {
            SMALL_NUMBERS[self.rng.random_range(0..SMALL_NUMBERS.len())].to_string()
        }
    }

    /// Applies one random mutation in place.
    pub fn mutate(&mut self, data: &mut Vec<u8>) {
        match self.rng.random_range(0..20u32) {
            0 if !data.is_empty() => {
                let i = self.rng.random_range(0..data.len());
                data[i] ^= 1 << self.rng.random_range(0..8);
            }
            1 if !data.is_empty() => {
                let i = self.rng.random_range(0..data.len());
                data[i] = INTERESTING_BYTES[self.rng.random_range(0..INTERESTING_BYTES.len())];
            }
            2 => {
                let at = self.pos(data);
                let n = self.rng.random_range(1..8);
                let bytes: Vec<u8> = (0..n)
                    .map(|_| INTERESTING_BYTES[self.rng.random_range(0..INTERESTING_BYTES.len())])
                    .collect();
                data.splice(at..at, bytes);
            }
            3 => {
                let (a, b) = self.range(data);
                data.drain(a..b);
            }
            4 => {
                let (a, b) = self.range(data);
                let copy = data[a..b].to_vec();
                let times = self.rng.random_range(1..4);
                for _ in 0..times {
                    data.splice(b..b, copy.iter().copied());
                }
            }
            5 if !self.corpus.is_empty() => {
                let other = &self.corpus[self.rng.random_range(0..self.corpus.len())];
                let (a, b) = self.range(other);
                let chunk = other[a..b].to_vec();
                let at = self.pos(data);
                if self.rng.random_bool(0.5) {
                    let end = (at + chunk.len()).min(data.len());
                    data.splice(at..end, chunk);
                } else {
                    data.splice(at..at, chunk);
                }
            }
            6..=8 => self.replace_number(data),
            9 => self.line_edit(data),
            10 => self.nest(data),
            11 => {
                let at = self.pos(data);
                data.truncate(at);
            }
            12 => {
                if data.starts_with(BOM) || self.rng.random_bool(0.2) {
                    let at = self.pos(data);
                    data.splice(at..at, BOM.iter().copied());
                } else {
                    data.splice(0..0, BOM.iter().copied());
                }
            }
            13 => {
                let at = self.pos(data);
                let odd = ODD_BYTES[self.rng.random_range(0..ODD_BYTES.len())];
                data.splice(at..at, odd.iter().copied());
            }
            14 => {
                let at = self.pos(data);
                let n = self.rng.random_range(1_000..100_000);
                // Digit runs are huge numbers; the other fills are long lines of one byte.
                let fills: &[u8] = if self.profile.huge_numbers {
                    b"9a ,0-"
                } else {
                    b"a ,-x\t"
                };
                let fill = fills[self.rng.random_range(0..fills.len())];
                data.splice(at..at, std::iter::repeat_n(fill, n));
            }
            15 => self.line_endings(data),
            16 if !self.dictionary.is_empty() => {
                let at = self.pos(data);
                let word = self.dictionary[self.rng.random_range(0..self.dictionary.len())];
                data.splice(at..at, word.bytes());
            }
            17 => self.swap_tokens(data),
            18 if data.len() >= 4 => {
                let at = self.rng.random_range(0..=data.len() - 4);
                let word: u32 = [0, 1, 0x7fff_ffff, 0xffff_ffff, 0x8000_0000, 0x0001_0000]
                    [self.rng.random_range(0..6usize)];
                let bytes = if self.rng.random_bool(0.5) {
                    word.to_be_bytes()
                } else {
                    word.to_le_bytes()
                };
                data[at..at + 4].copy_from_slice(&bytes);
            }
            _ => {
                let at = self.pos(data);
                let n = self.number();
                data.splice(at..at, n.bytes());
            }
        }
    }

    /// Replaces one numeric token (a run of digits with its sign, point and exponent).
    fn replace_number(&mut self, data: &mut Vec<u8>) {
        let spans = number_spans(data);
        if spans.is_empty() {
            let at = self.pos(data);
            let n = self.number();
            data.splice(at..at, n.bytes());
            return;
        }
        let (a, b) = spans[self.rng.random_range(0..spans.len())];
        let n = self.number();
        data.splice(a..b, n.bytes());
    }

    fn line_edit(&mut self, data: &mut Vec<u8>) {
        let mut lines: Vec<Vec<u8>> = data.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
        let n = lines.len();
        let i = self.rng.random_range(0..n);
        match self.rng.random_range(0..4u32) {
            0 => {
                let times = if self.rng.random_bool(0.1) {
                    self.rng.random_range(10..1000)
                } else {
                    1
                };
                let line = lines[i].clone();
                for _ in 0..times {
                    lines.insert(i, line.clone());
                }
            }
            1 if n > 1 => {
                lines.remove(i);
            }
            2 => {
                let j = self.rng.random_range(0..n);
                lines.swap(i, j);
            }
            _ => {
                let j = self.rng.random_range(0..n);
                let line = lines[j].clone();
                lines.insert(i, line);
            }
        }
        *data = lines.join(&b'\n');
    }

    fn nest(&mut self, data: &mut Vec<u8>) {
        let nests: Vec<Nest> = self.nests.iter().chain(COMMON_NESTS).copied().collect();
        let nest = nests[self.rng.random_range(0..nests.len())];
        let depth = if self.profile.deep_nesting && self.rng.random_bool(0.5) {
            // Up to ~200 KB of openers.
            let most = (200_000 / nest.open.len().max(1)).max(SHALLOW_NESTING + 1);
            self.rng.random_range(SHALLOW_NESTING + 1..=most)
        } else {
            self.rng.random_range(1..=SHALLOW_NESTING)
        };
        let mut open = Vec::new();
        let mut close = Vec::new();
        for level in 0..depth {
            if nest.indented {
                // Indentation grows quadratically; cap the step so ~200 KB stays ~200 KB.
                let indent = level.min(2_000);
                open.extend(std::iter::repeat_n(b' ', indent));
                open.extend_from_slice(nest.open.as_bytes());
                open.push(b'\n');
                if open.len() > 200_000 {
                    break;
                }
            } else {
                open.extend_from_slice(nest.open.as_bytes());
                close.extend_from_slice(nest.close.as_bytes());
            }
        }
        let closed = self.rng.random_bool(0.5);
        if self.rng.random_bool(0.5) {
            // Around the whole input.
            data.splice(0..0, open);
            if closed {
                data.extend_from_slice(&close);
            }
        } else {
            let at = self.pos(data);
            if closed {
                data.splice(at..at, close);
            }
            data.splice(at..at, open);
        }
    }

    fn line_endings(&mut self, data: &mut Vec<u8>) {
        let text = std::mem::take(data);
        *data = match self.rng.random_range(0..5u32) {
            0 => replace_bytes(&text, b"\n", b"\r\n"),
            1 => replace_bytes(&text, b"\r\n", b"\n"),
            2 => replace_bytes(&text, b"\n", b"\r"),
            3 => {
                let mut t = text;
                while t.last().is_some_and(|b| *b == b'\n' || *b == b'\r') {
                    t.pop();
                }
                t
            }
            _ => replace_bytes(&text, b"\n", b"\n\n"),
        };
    }

    fn swap_tokens(&mut self, data: &mut Vec<u8>) {
        let spans = token_spans(data);
        if spans.len() < 2 {
            return;
        }
        let (a0, a1) = spans[self.rng.random_range(0..spans.len())];
        let (b0, b1) = spans[self.rng.random_range(0..spans.len())];
        let replacement = data[b0..b1].to_vec();
        data.splice(a0..a1, replacement);
    }
}

fn replace_bytes(text: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len());
    let mut i = 0;
    while i < text.len() {
        if text[i..].starts_with(from) {
            out.extend_from_slice(to);
            i += from.len();
        } else {
            out.push(text[i]);
            i += 1;
        }
    }
    out
}

/// Byte ranges of numeric tokens: an optional sign, digits, point, exponent.
pub fn number_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < data.len() {
        let start = i;
        if (data[i] == b'-' || data[i] == b'+') && data.get(i + 1).is_some_and(u8::is_ascii_digit) {
            i += 1;
        }
        if data[i].is_ascii_digit() {
            while i < data.len()
                && (data[i].is_ascii_digit()
                    || data[i] == b'.'
                    || ((data[i] == b'e' || data[i] == b'E') && i > start)
                    || ((data[i] == b'-' || data[i] == b'+') && matches!(data[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i = start + 1;
        }
    }
    spans
}

/// Byte ranges of tokens separated by whitespace and punctuation.
fn token_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let sep = |b: u8| b.is_ascii_whitespace() || b",:;[]{}()<>\"'=".contains(&b);
    let mut spans = Vec::new();
    let mut i = 0;
    while i < data.len() {
        if sep(data[i]) {
            i += 1;
            continue;
        }
        let start = i;
        while i < data.len() && !sep(data[i]) {
            i += 1;
        }
        spans.push((start, i));
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_found_with_sign_and_exponent() {
        let spans = number_spans(b"a: -1.5e-3, 42 x7");
        let text = b"a: -1.5e-3, 42 x7";
        let found: Vec<&[u8]> = spans.iter().map(|&(a, b)| &text[a..b]).collect();
        assert_eq!(found, [&b"-1.5e-3"[..], b"42", b"7"]);
    }

    #[test]
    fn generation_is_deterministic_and_profiles_are_kept() {
        let corpus = vec![
            b"{\"a\": [1, 2.5, 3]}\n".to_vec(),
            b"1 2 3\n4 5 6\n".to_vec(),
        ];
        let shallow = Profile::without(&[Class::DeepNesting, Class::HugeNumbers]);
        let run = |seed| {
            let mut m = Mutator::new(seed, &corpus, &["rows:"], &[], &shallow);
            (0..500).map(|_| m.generate()).collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        for input in run(9) {
            let text = String::from_utf8_lossy(&input);
            assert!(!text.contains("18446744073709551615"));
            assert!(!text.contains(&"[".repeat(1000)));
        }
    }
}
