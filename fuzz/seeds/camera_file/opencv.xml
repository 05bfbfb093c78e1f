<?xml version="1.0"?>
<opencv_storage>
<camera_count>6</camera_count>
<name_0>"cam0"</name_0>
<image_width_0>604</image_width_0>
<image_height_0>288</image_height_0>
<camera_matrix_0 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    523.079343885801 0.0 301.61428353755537 0.0 332.5537550532245 141.97020170948485 0.0 0.0 1.0</data></camera_matrix_0>
<distortion_coefficients_0 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.059541133004353264 0.011908226600870653 0.0 0.0 0.0</data></distortion_coefficients_0>
<rotation_matrix_0 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    0.030827889498869332 0.99952470766312 0.0 0.3280595757306654 -0.010118193449480506 -0.9446028461383836 -0.944153883644219 0.029120112161071576 -0.3282155740778693</data></rotation_matrix_0>
<translation_vector_0 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    0.021639976556714874 1.5000257331393252 3.167760232507165</data></translation_vector_0>
<name_1>"cam1"</name_1>
<image_width_1>604</image_width_1>
<image_height_1>288</image_height_1>
<camera_matrix_1 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    523.079343885801 0.0 304.70053269369697 0.0 332.5537550532245 141.029431048621 0.0 0.0 1.0</data></camera_matrix_1>
<distortion_coefficients_1 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.0806857516094366 0.01613715032188732 0.0 0.0 0.0</data></distortion_coefficients_1>
<rotation_matrix_1 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    -0.8400543911053683 0.5425021843131962 -8.326672684688674e-17 0.23088321892134023 0.3575183059086826 -0.904916349814007 -0.490919096394823 -0.7601789532442981 -0.42558947336523006</data></rotation_matrix_1>
<translation_vector_1 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -0.0068036335922117 1.289189722997717 3.3230365343586827</data></translation_vector_1>
<name_2>"cam2"</name_2>
<image_width_2>604</image_width_2>
<image_height_2>288</image_height_2>
<camera_matrix_2 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    523.079343885801 0.0 304.2352028713678 0.0 332.5537550532245 142.60030383176294 0.0 0.0 1.0</data></camera_matrix_2>
<distortion_coefficients_2 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.06718451650467655 0.01343690330093531 0.0 0.0 0.0</data></distortion_coefficients_2>
<rotation_matrix_2 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    -0.8563537214247576 -0.5163896821219115 8.326672684688674e-17 -0.1815108381282956 0.30100810897572566 -0.9361879800407723 0.4834378134196088 -0.8017080606610419 -0.3514997383031439</data></rotation_matrix_2>
<translation_vector_2 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -0.03790748258787913 1.5008713241647857 3.278643490116915</data></translation_vector_2>
<name_3>"cam3"</name_3>
<image_width_3>604</image_width_3>
<image_height_3>288</image_height_3>
<camera_matrix_3 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    523.079343885801 0.0 302.3777286030044 0.0 332.5537550532245 143.1665167085322 0.0 0.0 1.0</data></camera_matrix_3>
<distortion_coefficients_3 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.07406914079569347 0.014813828159138695 0.0 0.0 0.0</data></distortion_coefficients_3>
<rotation_matrix_3 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    -0.09092637560243089 -0.9958576174432798 -1.6653345369377348e-16 -0.39162309110965593 0.03575698739769889 -0.9194306892648074 0.9156220556154837 -0.08360050019249377 -0.3932520917147689</data></rotation_matrix_3>
<translation_vector_3 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -0.03215652387911749 1.3147358160428242 3.179427550710011</data></translation_vector_3>
<name_4>"cam4"</name_4>
<image_width_4>604</image_width_4>
<image_height_4>288</image_height_4>
<camera_matrix_4 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    523.079343885801 0.0 304.6735229599414 0.0 332.5537550532245 144.03237932222981 0.0 0.0 1.0</data></camera_matrix_4>
<distortion_coefficients_4 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.07155629034396835 0.014311258068793669 0.0 0.0 0.0</data></distortion_coefficients_4>
<rotation_matrix_4 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    0.8448018824224077 -0.5350792272697157 -5.551115123125783e-17 -0.17723556476637972 -0.279825736294866 -0.9435492101045809 0.5048735822337098 0.797112148854526 -0.33123237781204523</data></rotation_matrix_4>
<translation_vector_4 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    0.015314415878569632 1.4228707961072018 3.2062075578168305</data></translation_vector_4>
<name_5>"cam5"</name_5>
<image_width_5>604</image_width_5>
<image_height_5>288</image_height_5>
<camera_matrix_5 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    523.079343885801 0.0 300.54095965147195 0.0 332.5537550532245 143.70940301428092 0.0 0.0 1.0</data></camera_matrix_5>
<distortion_coefficients_5 type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.10164864796640564 0.02032972959328113 0.0 0.0 0.0</data></distortion_coefficients_5>
<rotation_matrix_5 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    0.8263062124906271 0.5632211317052961 1.1102230246251565e-16 0.21497318118961126 -0.31538886795319193 -0.9242923743818418 -0.5205809971259161 0.7637485311094284 -0.3816852193360091</data></rotation_matrix_5>
<translation_vector_5 type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    0.035865096850091316 1.4202002314333302 3.185250873654929</data></translation_vector_5>
</opencv_storage>
