# ViSTA-SLAM preset: the official configs/7scenes.yaml values (zhangganlin/vista-slam).
# Official keys of the desktop run are accepted in any config file: output_dir is the output folder
# when -o is not given; device, STA_pretrain_path and random_seed are refused in one line each (the
# model comes from `--model DIR`, providers from `--providers`); rerun_* drive the Rerun view (docs/live-view.md).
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
# DBoW loop retrieval with the official vocabulary (it ships with the official repository); when the
# file is missing, the run uses token retrieval and says so in one line. null = token retrieval.
vocab_path: pretrains/ORBvoc.txt

# vista-edge keys.
# Ablations of the paper's study: false chains relative poses without optimisation / skips loops.
pgo: true
loop_closure: true
