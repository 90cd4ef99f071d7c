# NetVLAD pooling. dim is filled from backbone.out_channels by place_model.build_place_model.
_target_: src.models.netvlad.NetVLAD
num_clusters: 64
dim: null
alpha: 100.0               # replaced by the vladv1 k-means initialisation (netvlad_init)
normalize_input: true
