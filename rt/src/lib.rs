//! What both real-time shells share.
