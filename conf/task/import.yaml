# Read a JSON document of task=export into the store at store.path (created if missing), in
# one transaction: a bad document (or a type training could not have made: an empty name, a
# size or weight <= 0, a pregrasp that is not rigid, has negative forces or a spread outside
# the hand's limits) changes nothing.
#   gkb task=import path=FILE [store.path=STORE] [task.existing=add] [task.replace=true]
name: import
# a type whose name the store has already, as train.existing: skip it (with a warning; its
# run is not added again, nor the file's force-table values when every type is skipped, so
# importing a file twice changes nothing; when only some are, all values are added, with a
# warning: the table does not say whose a value is), or add it as another type (its
# force-table values counted again)
existing: skip
replace: false   # true: the store becomes a copy of the document (ids included) instead of adding to it
