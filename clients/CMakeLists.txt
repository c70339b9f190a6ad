add_subdirectory(mrac)
