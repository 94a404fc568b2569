//! The policy quantiser (float -> fixed point) and the policy blob layout.
//! Owned by the agent-core work (issue 4); see `docs/quantisation.md`.
