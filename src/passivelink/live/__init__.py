"""Live real-time nodes: the controller halves as two processes that talk UDP (issue 5).

Modules, one concept each:
  packets    -- versioned, authenticated binary packet format; decoding never raises
  keys       -- shared HMAC key files (`passivelink keygen`, `--key-file`)
  session    -- handshake, per-session direction keys (HKDF), sequence window, clock-offset estimate
  stream     -- rows to disk as they are produced (Arrow IPC stream), readable after a crash
  parquet_rows -- a Parquet file read in row batches, page checksums verified
  merge      -- the merged live trace from the node files, batch by batch; rows matched by step or by time
  operator_feed -- the simulated master's operator inputs a block of periods at a time
  device     -- the Device interface a node drives, and the simulated master/slave devices
  clock      -- absolute-deadline scheduler (sleep then spin) and timing statistics
  safety     -- watchdog (hold / force ramp) and command limits
  signals    -- SIGINT/SIGTERM stop the node and proxy loops between periods
  node       -- the real-time loop of one half (`passivelink node master|slave`)
  proxy      -- user-space UDP impairment relay applying the simulator's channel models
  orchestrate-- `passivelink live`: three processes on loopback (or two namespaces), trace merge

See docs/live.md.
"""
