mode: pseudo_dense
