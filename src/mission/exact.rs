//! Fixed-length arrays that refuse the wrong length, both ways.
//!
//! serde reads `[f64; 3]` by taking three elements, and the `toml` crate does not complain
//! about a fourth: `center_m = [0, 0, -5, 1]` would be read as `[0, 0, -5]` without a word.
//! [`Exact`] reads the whole array and refuses any length but `N` with serde's own message
//! ("invalid length 4, expected an array of length 3"), so a short and a long array read the
//! same. It derefs to `[T; N]`, so the schema can use it where it used the array.

use std::fmt;
use std::marker::PhantomData;
use std::ops::Deref;

use serde::de::{Deserialize, Deserializer, Error, SeqAccess, Visitor};

/// `[T; N]`, read from an array of exactly `N` elements.
#[derive(Clone, Copy, PartialEq)]
pub struct Exact<T, const N: usize>(pub [T; N]);

impl<T, const N: usize> Deref for Exact<T, N> {
    type Target = [T; N];

    fn deref(&self) -> &[T; N] {
        &self.0
    }
}

impl<T: fmt::Debug, const N: usize> fmt::Debug for Exact<T, N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl<'de, T: Deserialize<'de>, const N: usize> Deserialize<'de> for Exact<T, N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_seq(ExactVisitor(PhantomData))
    }
}

struct ExactVisitor<T, const N: usize>(PhantomData<T>);

impl<'de, T: Deserialize<'de>, const N: usize> Visitor<'de> for ExactVisitor<T, N> {
    type Value = Exact<T, N>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an array of length {N}")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut items = Vec::with_capacity(N);
        while let Some(x) = seq.next_element()? {
            items.push(x);
        }
        let len = items.len();
        <[T; N]>::try_from(items).map(Exact).map_err(|_| A::Error::invalid_length(len, &self))
    }
}

/// A list of `[from, to]` pairs, and where it stands in the file.
pub type Pairs = toml::Spanned<Vec<[i64; 2]>>;

/// `deserialize_with` for a list of `[from, to]` pairs kept as plain arrays: each pair must
/// have exactly two ids.
pub fn pairs<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Pairs>, D::Error> {
    let read = Option::<toml::Spanned<Vec<Exact<i64, 2>>>>::deserialize(d)?;
    Ok(read.map(|s| {
        let span = s.span();
        toml::Spanned::new(span, s.into_inner().into_iter().map(|p| p.0).collect())
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    struct Doc {
        v: Exact<f64, 3>,
        #[serde(default, deserialize_with = "pairs")]
        e: Option<toml::Spanned<Vec<[i64; 2]>>>,
    }

    #[test]
    fn only_the_exact_length_is_read() {
        let ok: Result<Doc, _> = toml::from_str("v = [1.0, 2.0, 3.0]\ne = [[1, 2], [2, 3]]");
        let Ok(doc) = ok else { panic!("{ok:?}") };
        assert_eq!(doc.v[2], 3.0);
        assert_eq!(format!("{:?}", doc.v), "[1.0, 2.0, 3.0]");
        assert_eq!(doc.e.map(|e| e.into_inner()), Some(vec![[1, 2], [2, 3]]));
        for (text, len) in [("v = [1.0, 2.0]", "2"), ("v = [1.0, 2.0, 3.0, 4.0]", "4"), ("v = []", "0")] {
            let e = toml::from_str::<Doc>(text).err().map(|e| e.message().to_string()).unwrap_or_default();
            assert!(e.contains(&format!("invalid length {len}, expected an array of length 3")), "{text}: {e}");
        }
        let e = toml::from_str::<Doc>("v = [1.0, 2.0, 3.0]\ne = [[1, 2], [1, 3, 2]]").err();
        assert!(e.is_some_and(|e| e.message().contains("invalid length 3, expected an array of length 2")));
    }
}
