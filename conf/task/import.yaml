# Read a JSON document of task=export into the store at store.path (created if missing), in
# one transaction: a bad document changes nothing.
#   gkb task=import path=FILE [store.path=STORE] [task.replace=true]
name: import
replace: false   # true: the store becomes a copy of the document (ids included) instead of adding to it
