# Write the whole store at store.path as one JSON document (format gkb-store: the types with
# their distributions, samples and pregrasp sets, the force table, the runs):
#   gkb task=export path=FILE [store.path=STORE]
name: export
