#!/usr/bin/env bash
# The simulator's tables of docs/results.md: the sweeps (labelprop-infer -m) then labelprop-report on them.
# Usage: bash tools/results_sim.sh [OUT [SWEEP...]]   (default runs/results, every sweep; the report goes to
# OUT/report once every sweep is done). A sweep with OUT/SWEEP/done is not run again.
set -euo pipefail
out=${1:-runs/results}
only=" ${*:2} "
bin=$(dirname "$(command -v labelprop-infer || echo .venv/bin/labelprop-infer)")
[ -x "$bin/labelprop-infer" ] || bin=.venv/bin
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}   # one torch thread per job: the 2 shared cores are oversubscribed
common=(data=sim progress=false output.labels=false output.poses=false)
infer() { local dir=$1; shift; [ -f "$out/$dir/done" ] && return 0
  [ "$only" = "  " ] || [[ "$only" == *" $dir "* ]] || return 0
  /usr/bin/time -f "$dir: %U s user, %e s wall" nice -n 10 "$bin/labelprop-infer" -m "$@" "${common[@]}" \
    hydra.sweep.dir="$out/$dir" 2>&1 | grep -E "^$dir:|Error|error" || true
  if [ -f "$out/$dir/multirun.yaml" ]; then touch "$out/$dir/done"; else echo "$dir: the sweep did not start"; fi; }
# Sensor shift (Tables 2 and 8): trained on simulated hdl64; the sensor-shift targets' stand-ins, 4 frames each
tg=(target=sk,sk32,pff,ns 'report.columns=[sk,sk32,pff,ns]')
infer sk_labelprop experiment=cross_dataset_sk "${tg[@]}" dataset.frames=4 pipeline=labelprop segmenter=kpconv_small segmenter.checkpoint=demo segmenter.device=cpu
infer sk_single_scan experiment=cross_dataset_sk "${tg[@]}" dataset.frames=4 pipeline=single_scan segmenter=kpconv_small segmenter.checkpoint=demo_single_scan segmenter.device=cpu
infer sk_pseudo_dense experiment=cross_dataset_sk "${tg[@]}" dataset.frames=4 pipeline=pseudo_dense segmenter=kpconv_small segmenter.checkpoint=demo_pseudo_dense segmenter.device=cpu
infer sk_single_scan_srunet experiment=cross_dataset_sk "${tg[@]}" dataset.frames=4 pipeline=single_scan segmenter=srunet_small segmenter.checkpoint=demo_single_scan segmenter.device=cpu
infer sk_labelprop_srunet experiment=cross_dataset_sk "${tg[@]}" dataset.frames=4 pipeline=labelprop segmenter=srunet_small segmenter.checkpoint=demo segmenter.device=cpu
infer sk_pseudo_dense_srunet experiment=cross_dataset_sk "${tg[@]}" dataset.frames=4 pipeline=pseudo_dense segmenter=srunet_small segmenter.checkpoint=demo_pseudo_dense segmenter.device=cpu
# Trained on simulated hdl32, the nuScenes stand-in's sensor (Table 10's rows): evaluated on ns, sk, sk32, pff
nst=(experiment=cross_dataset_ns target=ns,sk,sk32,pff 'report.columns=[ns,sk,sk32,pff]' dataset.frames=4 segmenter=srunet_small segmenter.device=cpu)
infer ns_labelprop_srunet "${nst[@]}" pipeline=labelprop segmenter.checkpoint=demo_hdl32
infer ns_single_scan_srunet "${nst[@]}" pipeline=single_scan segmenter.checkpoint=demo_hdl32_single_scan
# Reflectivity (Table 7): srunet_small single-scan models trained with reflectivity, without it, with its dropout
rf=(experiment=reflectivity target=sk,sk32,pff,ns 'report.columns=[sk,sk32,pff,ns]' dataset.frames=4 segmenter=srunet_small segmenter.device=cpu)
infer reflectivity_with "${rf[@]}" reflectivity=with segmenter.checkpoint=demo_single_scan_reflectivity
infer reflectivity_without "${rf[@]}" reflectivity=without segmenter.checkpoint=demo_single_scan
infer reflectivity_dropout "${rf[@]}" reflectivity=dropout segmenter.checkpoint=demo_single_scan_reflectivity_dropout
# Reflectivity (Table 6): the SRU-Net rows, with and without, on sk and the scene-shift target sp
rm6=(experiment=reflectivity_models dataset.frames=4 segmenter=srunet_small segmenter.device=cpu)
infer reflmodels_with "${rm6[@]}" reflectivity=with segmenter.checkpoint=demo_single_scan_reflectivity
infer reflmodels_without "${rm6[@]}" reflectivity=without segmenter.checkpoint=demo_single_scan
# The backbone of 3DLabelProp (Table 16): each backbone's cluster model on the same targets
bb=(experiment=backbones target=sk,sk32,pff,ns 'report.columns=[sk,sk32,pff,ns]' dataset.frames=4 segmenter.device=cpu)
infer backbones_kpconv "${bb[@]}" segmenter=kpconv_small segmenter.checkpoint=demo
infer backbones_srunet "${bb[@]}" segmenter=srunet_small segmenter.checkpoint=demo
# Geometric ablations of 3DLabelProp (Table 15) with the oracle segmenter (propagation alone) on sk:
# d_p on 12 frames, N_s on 24; K_c with the cluster model `demo` (K_c decides the network's point sets, which
# the oracle ignores), 4 frames
abl=(source=sk target=sk 'report.columns=[sk]' segmenter=ground_truth)
infer ablation_dp experiment=ablation_dp "${abl[@]}" dataset.frames=12
infer ablation_ns experiment=ablation_ns "${abl[@]}" dataset.frames=24
infer ablation_kc experiment=ablation_kc source=sk target=sk 'report.columns=[sk]' segmenter=kpconv_small \
  segmenter.checkpoint=demo segmenter.device=cpu dataset.frames=4
# SLAM perturbation (Table 4): 3DLabelProp with the oracle segmenter, exact vs perturbed poses, 12 frames
infer slam experiment=slam_perturbation pipeline=labelprop segmenter=ground_truth dataset.frames=12 \
  target=sk,ns 'report.columns=[sk,ns]'
for dir in sk_labelprop sk_single_scan sk_pseudo_dense sk_single_scan_srunet sk_labelprop_srunet sk_pseudo_dense_srunet \
    ns_labelprop_srunet ns_single_scan_srunet reflectivity_with reflectivity_without reflectivity_dropout \
    reflmodels_with reflmodels_without backbones_kpconv backbones_srunet ablation_dp ablation_ns ablation_kc slam; do [ -f "$out/$dir/done" ] || exit 0; done
nice -n 10 "$bin/labelprop-report" "$out"/sk_* "$out"/ns_* "$out"/reflectivity_* "$out"/reflmodels_* "$out"/backbones_* "$out"/ablation_* "$out"/slam \
  out="$out/report"
