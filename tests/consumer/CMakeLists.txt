# A navigation stack's view of ironcal: find_package + link, nothing else.
cmake_minimum_required(VERSION 3.16)
project(ironcal_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(ironcal REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE ironcal::core)
