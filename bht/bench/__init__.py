"""`bht bench`: the benchmarks of docs/benchmarks.md (control step, DOF growth, transport, loop,
lockstep, recording)."""
