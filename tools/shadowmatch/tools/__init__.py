"""shadowmatch tools: the command-line tools that drive every part (obs, match, evaluate, simulate, fit-cn0, demo)."""
