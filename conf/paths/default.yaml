# Where data, logs and caches go. PDR_VPR_ROOT overrides the project root (default: cwd, the folder the
# command runs in; hydra.job.chdir=true is refused, src/utils/runtime.py). src.data.synthetic writes its
# default city under the same ${paths.data_dir}/synthetic that data=synthetic reads.
root_dir: ${oc.env:PDR_VPR_ROOT,${cwd:}}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/logs
cache_dir: ${paths.root_dir}/.cache
output_dir: ${hydra:runtime.output_dir}
