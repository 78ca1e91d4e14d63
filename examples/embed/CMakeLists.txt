# A game engine's view of libcgp: built against the *installed* library through find_package(cgp).
cmake_minimum_required(VERSION 3.20)
project(cgp_embed_example LANGUAGES C)
find_package(cgp 0.1 REQUIRED)
add_executable(embed_example main.c)
target_link_libraries(embed_example PRIVATE cgp::cgp)
