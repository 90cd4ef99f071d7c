# @package _global_
# Your own images: `python -m src.retrieve database=FOLDER queries=FOLDER_OR_FILE ckpt_path=CKPT [k=25]`
# -> src/retrieval/folder_search.py (positions: src/data/folders.py; index cache: src/retrieval/index.py)
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: retrieve
database: ???               # folder of database images (searched recursively)
queries: ???                # folder of query images, or one image file
ckpt_path: null             # required: a checkpoint of `python -m src.train` (no silent untrained default)
k: 25                       # top-k per query
output: null                # folder for retrieval.csv / retrieval.json / grids/ (null: the Hydra run dir)
# positions: CSV beside the images (name,east,north or name,lat,lon) > @UTM names > EXIF GPS
database_csv: null          # null: the single *.csv at the top of the database folder, if any (skipped with a note
                            # when its header names no position column); none: no CSV
queries_csv: null           # null: the single *.csv at the top of the query folder, if any (as database_csv); none: no CSV
origin_wgs84: null          # [lat, lon] of the local frame for lat/lon positions (null: first database image)
pos_thr: 25.0               # a retrieved image within this many metres of the query is correct
recall_ns: [1, 5, 10, 20, 25]
# descriptors and index (cached; rebuilt when an image or the model changes)
image_size: [120, 160]      # (H, W) every image is resized to (as src.evaluate); null keeps native size
batch_size: 32
num_workers: 0
device: auto                # auto | cpu | cuda
index: exact                # exact (blocked torch search) | ivf | hnsw (faiss, for very large databases) | auto
index_params: {}            # kwargs of src.retrieval.search.build_index: ivf nlist (null: default), nprobe,
                            # max_train, seed; hnsw hnsw_m (>= 2), ef_search, ef_construction; auto exact_limit
cache_dir: null             # null: <database>/.pdr_vpr_index/
rebuild: false              # ignore the cache
grids: true                 # grids/<query>.png: query + top grid_k
grid_k: 5
max_grids: 100
on_error: raise             # unreadable image: raise | skip
progress: true
