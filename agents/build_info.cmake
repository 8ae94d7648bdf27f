# Writes build_info.cc with the commit the tree is at when it is built (not configured), "-dirty" when
# tracked files differ from it; configure_file leaves the file alone when nothing changed, so only a new
# commit recompiles it. Run by the navchat_build_info target: cmake -DSOURCE_DIR= -DIN= -DOUT= -P this.
execute_process(COMMAND git rev-parse --short HEAD WORKING_DIRECTORY ${SOURCE_DIR}
                OUTPUT_VARIABLE NAVCHAT_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT NAVCHAT_GIT_COMMIT)
  set(NAVCHAT_GIT_COMMIT unknown)
else()
  execute_process(COMMAND git status --porcelain --untracked-files=no WORKING_DIRECTORY ${SOURCE_DIR}
                  OUTPUT_VARIABLE changes OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(changes)
    string(APPEND NAVCHAT_GIT_COMMIT "-dirty")
  endif()
endif()
configure_file(${IN} ${OUT} @ONLY)
