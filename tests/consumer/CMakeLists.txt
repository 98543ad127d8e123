cmake_minimum_required(VERSION 3.25)
project(clbvh_consumer LANGUAGES CXX)
find_package(clbvh 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE clbvh::clbvh)
# Written against the names that moved (CHANGELOG.md): compiles with deprecation warnings,
# which run_consumer_test.cmake expects to see.
add_executable(consumer_old_names old_names.cpp)
target_link_libraries(consumer_old_names PRIVATE clbvh::clbvh)
