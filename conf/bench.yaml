# labelprop-bench: run benchmark suites and write bench.json in the run dir.
# A suite is an entry point in the group "labelprop.benchmarks" (the core ships
# "geometric"; the kpconv and srunet plugins ship theirs). Each suite's options
# are passed to it as keyword arguments.
suites: [geometric, kpconv, srunet]
options:
  geometric: {}
  kpconv: {}
  srunet: {}

hydra:
  run:
    dir: runs/bench/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/bench-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
