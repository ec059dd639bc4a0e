//! The key expressions of the exchange: `resync/<scenario>/<dg>/state`, one per publishing
//! agent; a subscriber names each in-neighbour's key exactly (no wildcard), so it receives
//! from those DGs and no others.

use crate::error::MeshError;
use zenoh::key_expr::KeyExpr;

/// The key DG `dg` of `scenario` publishes its state on: `resync/<scenario>/<dg>/state`.
/// Refuses names that are not one valid key chunk each.
pub fn state_key(scenario: &str, dg: &str) -> Result<KeyExpr<'static>, MeshError> {
    check_chunk("scenario", scenario)?;
    check_chunk("dg", dg)?;
    KeyExpr::try_from(format!("resync/{scenario}/{dg}/state"))
        .map_err(|e| MeshError::Config(format!("key of {scenario}/{dg}: {e}")))
}

/// `what` = `name` must be one non-empty key chunk without wildcards or Zenoh's reserved
/// characters (so a DG's name cannot address several keys).
pub(crate) fn check_chunk(what: &str, name: &str) -> Result<(), MeshError> {
    if name.is_empty() || name.contains(['/', '*', '$', '#', '?']) {
        return Err(MeshError::Config(format!(
            "{what}: {name:?} is not a key chunk (non-empty, no '/', '*', '$', '#', '?')"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_key_per_dg() {
        assert_eq!(
            state_key("paper", "dg2").unwrap().as_str(),
            "resync/paper/dg2/state"
        );
        assert!(state_key("paper", "**").is_err());
        assert!(state_key("a/b", "dg1").is_err());
        assert!(state_key("paper", "").is_err());
    }
}
