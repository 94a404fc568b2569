//! Replay protection of a robot's inbox (`docs/wire.md`, "Replays"): a frame is
//! taken only if its envelope sequence number is newer than the last one taken
//! from the same sender and kind. Senders: the cloud (policy headers, policy
//! chunks, map tiles: one count per kind) and every neighbour robot (its
//! `PoseForecast`s, by the robot id inside the authenticated payload).
//!
//! Fixed size, no heap; comparisons only on the received numbers. The state
//! lives as long as the robot runs: a sender that restarts must count on from
//! above its last number (the host processes start their counters at their
//! start time in nanoseconds, so a restarted trainer is always newer).

use shared::replay::{LastSeq, SenderSeqs, Verdict};
use shared::{Header, Kind, Message, PoseForecast};

/// Neighbour robots whose forecast counts are kept: 64, so that in the largest crowd the
/// scenarios test (64 robots) every robot keeps a slot for each of the 63 others it ever has in
/// its neighbour table (10 bytes each). Never freed (a forgotten neighbour's recorded frames would
/// be fresh again); a team larger than this loses the radio of the robots beyond it, counted as
/// `replayed`. With 32, robots of a 64-robot crowd went deaf to every robot they met after their
/// first 32, their nearest neighbour included.
pub const MAX_RADIO_PEERS: usize = 64;

/// The last accepted sequence numbers of the inbox's senders.
#[derive(Debug, Clone, Copy)]
pub struct InboxSeqs {
    policy_header: LastSeq,
    policy_chunk: LastSeq,
    map_tile: LastSeq,
    forecasts: SenderSeqs<MAX_RADIO_PEERS>,
}

impl Default for InboxSeqs {
    fn default() -> Self {
        Self::new()
    }
}

impl InboxSeqs {
    /// Nothing heard yet (`const`).
    pub const fn new() -> Self {
        InboxSeqs {
            policy_header: LastSeq::NEW,
            policy_chunk: LastSeq::NEW,
            map_tile: LastSeq::NEW,
            forecasts: SenderSeqs::new(),
        }
    }

    /// Whether the decoded frame `h`, `m` is newer than the last one of its
    /// sender and kind (and if so, remembers it). Kinds a robot does not take
    /// are passed (they are counted as unexpected afterwards).
    pub fn fresh(&mut self, h: &Header, m: &Message) -> bool {
        match (h.kind, m) {
            (Kind::PolicyHeader, _) => self.policy_header.accept(h.seq),
            (Kind::PolicyChunk, _) => self.policy_chunk.accept(h.seq),
            (Kind::MapTile, _) => self.map_tile.accept(h.seq),
            (_, Message::PoseForecast(f)) => self.fresh_forecast(h, f),
            _ => true,
        }
    }

    /// [`InboxSeqs::fresh`] for a forecast decoded on its own (`shared::envelope::decode_forecast`).
    pub fn fresh_forecast(&mut self, h: &Header, f: &PoseForecast) -> bool {
        self.forecasts.accept(f.robot, h.seq) == Verdict::Fresh
    }

    /// What [`InboxSeqs::fresh_forecast`] would say, remembering nothing: for a forecast frame
    /// dropped before its tag is checked (`Agent`'s inbox, a far robot the full neighbour table
    /// would not take), which is counted as the authentic frame would have been.
    ///
    /// Such a frame does not advance its sender's last accepted number, and that is safe: the
    /// state stays what it would be had the frame been lost on the radio, which every sender
    /// and receiver already has to live with. A later copy of the frame (a replay of it) is
    /// then taken only if it is authentic, newer than everything taken from its sender, and
    /// newer (by its step) than that robot's entry in the neighbour table: exactly what the
    /// original frame delivered late would be, and an attacker who can record and send frames
    /// again can also hold one back and deliver it late. Once a newer frame of the sender has
    /// been taken, the copy is a replay as before. The one difference from advancing: a robot
    /// heard only while far gets its slot here (of [`MAX_RADIO_PEERS`]) when a frame of it is
    /// first taken, not when one is first heard.
    pub fn forecast_would_be_fresh(&self, h: &Header, f: &PoseForecast) -> bool {
        self.forecasts.check(f.robot, h.seq) == Verdict::Fresh
    }
}
