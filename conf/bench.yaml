# labelprop-bench: run benchmark suites and write bench.json in the run dir.
# A suite is an entry point in the group "labelprop.benchmarks" (the core ships
# "geometric"; the kpconv and srunet plugins ship theirs). Each suite's options
# are passed to it as keyword arguments.
suites: [geometric, kpconv, srunet]
overwrite: false   # true: replace the bench.json of an earlier run in hydra.run.dir (refused otherwise)
options:
  geometric:             # the geometric stages on a ~120k-point sequence, vs scipy baselines
    sequence_root: null  # a SemanticKITTI tree; null: simulate a drive with `sensor`
    sensor: hdl64        # simulator sensor when sequence_root is null; null: the built-in synthetic street
    frames: 40
    num_scans: 20        # N_s
    baseline_frames: 3   # last frames whose scans the cKDTree / kmeans2 baselines time, after all frames
    memory_frames: 1000  # reference-cloud memory at frame 100 vs this frame
    seed: 0
    workers: 2           # propagator.workers: the issue's goal is for 2 CPU cores (1: one process)
    overlap: true        # pipeline.overlap: the clusterer and the densifier in a thread beside the insert's preparation
  pipeline:              # the whole frame (odometry, geometric stages, network, fuser) of 3DLabelProp and both baselines
    sequence_root: null  # a SemanticKITTI tree (first sequence); null: simulate `sensor` on scene `scene_seed`
    sensor: hdl64
    scene_seed: 90210    # the unseen drive of docs/results.md
    frames: 30
    num_scans: 20        # N_s; the first num_scans frames are warm-up (the window fills)
    warmup: null         # frames left out of the timings (null: num_scans)
    segmenter: srunet_small   # the CPU preset of the whole frame (kpconv_small: the same three checkpoint names)
    checkpoints: {labelprop: demo, single_scan: demo_single_scan, pseudo_dense: demo_pseudo_dense}  # per method; "" = none
    methods: [labelprop, single_scan, pseudo_dense]
    odometry: [poses, kiss_icp]   # timed apart on the same scans
    device: cpu
    threads: null        # torch threads for the suite (null: unchanged)
    overrides: [propagator.workers=2]   # labelprop-infer overrides for every method (2 cores: as the geometric suite)
  kpconv:                # pyramid + forward (+ train step) on a batch of clusters
    num_clusters: 20
    points_per_cluster: 4000
    device: cpu
    variants: [kpconv_small, kpconv]
    repeats: 3
    backward: true
    threads: null        # torch threads for the suite (null: unchanged); 1 avoids contention on shared CPUs
  srunet:                # torch-only sparse conv layer and SRU-Net forward vs spconv 2.3.8 (when importable)
    num_voxels: 100000
    device: cpu
    compare_spconv: true
    repeats: 5
    network_repeats: 2
    threads: null

hydra:
  run:
    dir: runs/bench/${oc.env:LABELPROP_RUN_STAMP,unnamed}  # date_time.microseconds-pid-random: never shared
  sweep:
    dir: runs/bench-multirun/${oc.env:LABELPROP_RUN_STAMP,unnamed}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    app_name: labelprop-bench
