# List the installed backends (with availability), hands, materials and objects
name: info
