# Run directories: logs/<task_name>/runs/<timestamp> and logs/<task_name>/multiruns/<timestamp>/<job>; the
# timestamp carries microseconds, so two runs started in the same second (two terminals, a script) never share a folder
# A job folder is <job number>_<overrides>; path-valued overrides are left out of the name (their
# '/' would nest the folder; the job number keeps jobs apart and .hydra/overrides.yaml lists them).
# The overrides part is cut at 120 bytes with a hash of the whole (${short_dirname:...},
# src/utils/resolvers.py): many overrides would exceed the file-name limit (255 bytes).
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S_%f}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S_%f}
  subdir: ${hydra.job.num}_${short_dirname:${hydra.job.override_dirname}}
job:
  chdir: false
  config:
    override_dirname:
      exclude_keys: [ckpt_path, vpr.ckpt_path, paths.root_dir, paths.log_dir, paths.data_dir, paths.cache_dir,
                     paths.output_dir, data.root, places365_root, pretrain_stage.data.root, backbone.init_from,
                     backbone.weights, output, out,
                     # src.pdr / src.localize / src.fusion: the IMU recording (a file or a folder), the real
                     # walk's photos, database and its files, a saved measured.npz
                     recording, photos, database, measured_retrievals, recorded.truth, recorded.photo_times,
                     recorded.database_csv, recorded.cache_dir,
                     # src.retrieve: its image folders, CSVs and index cache; src.pdr.crossval: its logs
                     queries, database_csv, queries_csv, cache_dir, folder]
