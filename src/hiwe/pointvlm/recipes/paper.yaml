# The paper's PointVLM mixture (Table 3 "All"); no_vqa / no_lvis / no_pixel / no_sim / no_robo drop one source.
# The paper gives RoboPoint's 347k and the VQA 667k; it does not give the LVIS, Open X-Embodiment or SIMPLER
# counts: the 100k LVIS (RoboPoint's own LVIS share) and 50k each of robot and simulated observations are this
# project's choices. Paths are relative to --data_root; point them at your copies of each source.
name: paper
seed: 0
n_points: 5
shard_size: 5000
target: {family: qwen2_vl, min_pixels: 3136, max_pixels: 1003520}
sources:
  - name: pixel        # RoboPoint point-prediction data (object and free-space references)
    reader: robopoint
    path: ${data_root}/robopoint/robopoint_1432k.json
    options: {image_root: "${data_root}/robopoint/images"}
    count: 347000
  - name: lvis         # points sampled inside LVIS masks, with the category name
    reader: coco
    path: ${data_root}/lvis/lvis_v1_train.json
    options: {image_root: "${data_root}/coco/train2017"}
    count: 100000
  - name: robo         # Open X-Embodiment observations (a LeRobot v3 conversion), with point annotations if you have them
    reader: lerobot
    path: ${data_root}/oxe_lerobot
    options: {stride: 20}
    count: 50000
  - name: sim          # SIMPLER observations (a LeRobot v3 conversion)
    reader: lerobot
    path: ${data_root}/simpler_lerobot
    options: {stride: 20}
    count: 50000
  - name: vqa          # TDIUC visual question answering
    reader: tdiuc
    path: ${data_root}/TDIUC
    count: 667000
