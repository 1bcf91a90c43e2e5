//! Decoding speed of `read_mcap`: 7-joint JointState messages from an MCAP file in memory,
//! against the mcap crate's own message iterator (which only links and copies each message,
//! no CDR decoding) as the peer. Target: at least 1 M messages per second.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use nullspace_import::{read_mcap, ImportParams, JointOrder};

#[allow(clippy::unwrap_used)]
#[path = "../tests/it/writer.rs"]
mod writer;

use writer::{bag, lwr4_messages, BagOptions, LWR4};

fn bench(c: &mut Criterion) {
    let count = 100_000;
    let messages = lwr4_messages(count, 1000.0);
    let params = ImportParams {
        joints: JointOrder::Names(LWR4.iter().map(|s| s.to_string()).collect()),
        ..ImportParams::default()
    };
    let mut group = c.benchmark_group("import");
    group.throughput(Throughput::Elements(count as u64));
    group.sample_size(20);
    for (name, zstd) in [("plain", false), ("zstd", true)] {
        let bytes =
            bag(BagOptions { zstd, chunk_size: 1 << 20, ..BagOptions::default() }, &messages);
        group.bench_with_input(BenchmarkId::new("read_mcap", name), &bytes, |b, bytes| {
            b.iter(|| {
                let rec = read_mcap(&bytes[..], &params).expect("read");
                assert_eq!(rec.len(), count);
                rec
            })
        });
        group.bench_with_input(
            BenchmarkId::new("mcap_message_reader", name),
            &bytes,
            |b, bytes| {
                b.iter(|| {
                    let mut n = 0usize;
                    for m in mcap::io::MessageReader::new(&bytes[..]) {
                        n += m.expect("message").data.len();
                    }
                    n
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
