//! In-process cost of `shared::encode` + `shared::decode` of one transition envelope.
use std::time::Instant;
fn main() {
    let mut buf = [0u8; shared::MAX_FRAME];
    let n_iter = 200_000u32;
    let msgs: Vec<shared::Message> = (0..1000)
        .map(|i| shared::Message::Transition(transport::bench::sample_transition(i)))
        .collect();
    let t = Instant::now();
    let mut total = 0usize;
    for i in 0..n_iter {
        total += shared::encode(&msgs[(i % 1000) as usize], 1, i, None, &mut buf).unwrap();
    }
    let enc = t.elapsed().as_nanos() as f64 / n_iter as f64;
    let n = shared::encode(&msgs[0], 1, 0, None, &mut buf).unwrap();
    let t = Instant::now();
    for _ in 0..n_iter {
        let r = shared::decode(&buf[..n], 1, None).unwrap();
        std::hint::black_box(r);
    }
    let dec = t.elapsed().as_nanos() as f64 / n_iter as f64;
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
    let t = Instant::now();
    for _ in 0..n_iter {
        std::hint::black_box(crc.checksum(std::hint::black_box(&buf[..n])));
    }
    let c = t.elapsed().as_nanos() as f64 / n_iter as f64;
    let crc16 = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);
    let t = Instant::now();
    for _ in 0..n_iter {
        std::hint::black_box(crc16.checksum(std::hint::black_box(&buf[..n])));
    }
    let c16 = t.elapsed().as_nanos() as f64 / n_iter as f64;
    let t0 = transport::bench::sample_transition(5);
    let t = Instant::now();
    for _ in 0..n_iter {
        std::hint::black_box(
            postcard::to_slice(std::hint::black_box(&t0), &mut buf)
                .unwrap()
                .len(),
        );
    }
    let pc = t.elapsed().as_nanos() as f64 / n_iter as f64;
    let len = postcard::to_slice(&t0, &mut buf).unwrap().len();
    let t = Instant::now();
    for _ in 0..n_iter {
        std::hint::black_box(
            postcard::from_bytes::<shared::Transition>(std::hint::black_box(&buf[..len])).unwrap(),
        );
    }
    let pd = t.elapsed().as_nanos() as f64 / n_iter as f64;
    println!("postcard alone: serialize {pc:.0} ns, deserialize {pd:.0} ns");
    println!("frame {n} B: encode {enc:.0} ns, decode {dec:.0} ns, crc32 table1 {c:.0} ns, table16 {c16:.0} ns ({total})");
}
