//! `cargo run -p transport-bench --release --example codec_cost`: in-process cost of each
//! part of one transition envelope's trip, to read `bench-transport`'s `p50_ns`
//! against `p50_ns_raw` with.
//!
//! Every figure is the **median** over 2000 blocks of 64 operations (ns per
//! operation), so time the process spent preempted by other load (2 shared cores)
//! does not count, as it does not in a latency p50.
use shared::transition_wire::{read_transition, write_transition};
use shared::{Message, Transition};
use std::hint::black_box;

/// Median ns per call of `f` (see `transport_bench::median_ns`).
fn median_ns(f: impl FnMut(usize)) -> f64 {
    transport_bench::median_ns(2000, f)
}

fn main() {
    let key = shared::AuthKey::new([0x5a; 32]);
    let mut buf = [0u8; shared::MAX_FRAME];
    let msgs: Vec<Message> = (0..1000)
        .map(|i| Message::Transition(transport_bench::sample_transition(i)))
        .collect();
    let enc = median_ns(|i| {
        black_box(shared::encode(black_box(&msgs[i % 1000]), 1, i as u64, &key, &mut buf).unwrap());
    });
    let n = shared::encode(&msgs[0], 1, 0, &key, &mut buf).unwrap();
    let frame = buf[..n].to_vec();
    let dec = median_ns(|_| {
        black_box(shared::decode(black_box(&frame), 1, &key).unwrap());
    });
    let dec_t = median_ns(|_| {
        black_box(shared::decode_transition(black_box(&frame), 1, &key).unwrap());
    });
    let crc16 = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);
    let c16 = median_ns(|_| {
        black_box(crc16.checksum(black_box(&frame)));
    });
    let c_fast = median_ns(|_| {
        black_box(crc32fast::hash(black_box(&frame)));
    });
    assert_eq!(crc16.checksum(&frame), crc32fast::hash(&frame));
    // The two MACs over a transition frame's tagged bytes (header + payload), as
    // `shared::envelope` computes them: HMAC-SHA256 (sha2 uses SHA-NI where the CPU
    // has it) and SipHash-2-4-128.
    let body = &frame[..n - 16];
    let hmac = median_ns(|_| {
        use hmac::Mac;
        let mut m = <hmac::Hmac<sha2::Sha256> as Mac>::new_from_slice(&[0x5a; 32]).unwrap();
        m.update(black_box(body));
        black_box(m.finalize().into_bytes());
    });
    let sip = median_ns(|_| {
        use core::hash::Hasher;
        use siphasher::sip128::Hasher128;
        let mut h = siphasher::sip128::SipHasher24::new_with_key(&[0x5a; 16]);
        h.write(black_box(body));
        black_box(h.finish128());
    });
    let t0 = transport_bench::sample_transition(5);
    // The payload alone: protocol version 1's postcard (serde, element by element)
    // against version 2's fixed layout (shared::transition_wire).
    let mut pbuf = [0u8; shared::MAX_FRAME];
    let pc = median_ns(|_| {
        black_box(postcard::to_slice(black_box(&t0), &mut pbuf).unwrap().len());
    });
    let len = postcard::to_slice(&t0, &mut pbuf).unwrap().len();
    let pd = median_ns(|_| {
        black_box(postcard::from_bytes::<Transition>(black_box(&pbuf[..len])).unwrap());
    });
    let mut fbuf = [0u8; shared::MAX_FRAME];
    let fw = median_ns(|_| {
        black_box(write_transition(black_box(&t0), &mut fbuf).unwrap());
    });
    let flen = write_transition(&t0, &mut fbuf).unwrap();
    let fr = median_ns(|_| {
        black_box(read_transition(black_box(&fbuf[..flen])).unwrap());
    });
    let val = median_ns(|_| {
        black_box(black_box(&t0).validate());
    });
    let copy = median_ns(|i| {
        let mut out = [0u8; 400];
        out[..n].copy_from_slice(black_box(&frame));
        black_box(&mut out)[i % n] ^= 1;
    });
    let v = serde_json::json!({
        "frame_bytes": n,
        "message_size_of": std::mem::size_of::<Message>(),
        "decode_result_size_of": std::mem::size_of::<Result<(shared::Header, Message), shared::WireError>>(),
        "postcard_payload_bytes": len,
        "fixed_payload_bytes": flen,
        "encode_ns": enc,
        "decode_ns": dec,
        "decode_transition_ns": dec_t,
        "encode_plus_decode_ns": enc + dec,
        "postcard_serialize_ns": pc,
        "postcard_deserialize_ns": pd,
        "fixed_write_ns": fw,
        "fixed_read_ns": fr,
        "validate_ns": val,
        "crc32_slice16_ns": c16,
        "crc32_pclmul_crc32fast_ns": c_fast,
        "memcpy_frame_ns": copy,
        "mac_hmac_sha256_ns": hmac,
        "mac_siphash24_128_ns": sip,
        "loadavg": std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim(),
        "method": "median over 2000 blocks of 64 operations, ns per operation",
    });
    println!("{v}");
}
