# ViSTA-SLAM preset: the official configs/7scenes.yaml values (zhangganlin/vista-slam).
# Official keys that have no meaning on the device (device, rerun_*, output_dir, STA_pretrain_path,
# random_seed) are accepted in any config file and ignored; the model comes from `--model DIR`.
verbose: false
max_view_num: 400
neighbor_edge_num: 2
loop_edge_num: 3
loop_dist_min: 40
loop_nms: 40
loop_cand_thresh_neighbor: 5
point_conf_thres: 4.2
rel_pose_thres: 0.75
keyframe_detection: stride
stride: 5
flow_thres: 5.0
pgo_every: 500

# vista-edge keys.
# Official value pretrains/ORBvoc.txt; null = vocabulary-free loop retrieval from encoder tokens.
vocab_path: null
# Ablations of the paper's study: false chains relative poses without optimisation / skips loops.
pgo: true
loop_closure: true
