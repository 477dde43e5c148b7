//! Draining a subscriber without dropping its errors: the RT loops take the newest sample of a period and
//! count a failed receive (a lost connection to the publisher's data segment, too many borrowed samples)
//! instead of reading it as "nothing arrived".

use crate::Svc;
use iceoryx2::port::ReceiveError;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use std::fmt::Debug;

/// What one drain of a subscriber found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drained<T> {
    /// The newest sample received, None when nothing new arrived.
    pub newest: Option<T>,
    /// The receive error that ended the drain, if one did (samples before it are kept).
    pub error: Option<ReceiveError>,
}

impl<T> Drained<T> {
    /// A drain that found `sample` and no error (lock-step hands over a sample it already holds).
    pub fn of(sample: Option<T>) -> Self {
        Drained { newest: sample, error: None }
    }
}

/// Receives every pending sample and keeps the newest: `newer(candidate, kept)` says whether `candidate`
/// replaces the one kept so far. No allocation, lock or log.
#[inline]
pub fn drain_newest<T: Debug + Copy + ZeroCopySend + 'static>(
    sub: &Subscriber<Svc, T, ()>,
    newer: impl Fn(&T, &T) -> bool,
) -> Drained<T> {
    let mut out = Drained { newest: None, error: None };
    loop {
        match sub.receive() {
            Ok(Some(sample)) => {
                let s = *sample;
                if out.newest.as_ref().is_none_or(|n| newer(&s, n)) {
                    out.newest = Some(s);
                }
            }
            Ok(None) => break,
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
    }
    out
}
