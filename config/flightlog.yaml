# Flight log (flightsw/flightlog, docs/flightlog.md): every control tick's
# record, append-only, crash-safe. Loss on SIGKILL is at most
# flush_interval_s + 1/drain_rate_hz, which the loader keeps <= 1 s.
subdir: log             # the log's folder inside a run's --out folder
rotate_mb: 64.0         # start a new file after this size (no limit on the number of files)
flush_interval_s: 0.5   # longest a record waits in the writer before os.write
fsync: false            # fsync each chunk too (power loss, not only a crash; a disk round trip)
# Ring of per-tick records between the chain and its readers: 512 records is
# 5.12 s at 100 Hz, so the drain (below) can be late by 50 periods before it
# loses a record.
ring_capacity: 512
drain_rate_hz: 10.0     # log task rate (the executive's group for it should match)
chunk_records: 256      # writer buffer; a full buffer is written at once (2.56 s at 100 Hz)
