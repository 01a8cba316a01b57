//! Maximum-likelihood estimation over a whole log (placeholder while it is written).
