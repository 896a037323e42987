# A mini-mixture for a CPU check of the whole path: this project's generated scenes only
# (hiwe data pointing --output_dir ${data_root} ...). It is in the deployment scenes: not the paper's zero-shot data.
name: mini
seed: 0
n_points: 5
shard_size: 1000
target: {family: qwen2_5_vl, min_pixels: 3136, max_pixels: 65536}
sources:
  - name: sim
    reader: hiwe
    path: ${data_root}/train
    count: 256
