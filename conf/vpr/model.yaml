# Visual beacons through a trained place-recognition model -> src.localization.observer.ModelVPR
kind: model
ckpt_path: ${ckpt_path}    # any backbone's checkpoint (MSGC by default)
k: 25                      # candidates per frame (paper: top-25)
image_size: [120, 160]     # (H, W) as in src.evaluate on the city
batch_size: 64
device: cpu
